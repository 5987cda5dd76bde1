"""The documentation lives in the project: no reference to a document a clone does not have,
and every relative link of the README and docs/ leads to a file of the repository."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUTSIDE_DOCUMENT = "DESIGN" + ".md"  # the contract this project was built from: not in a clone
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _tracked_text_files() -> list[Path]:
    names = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
    ).stdout.split()
    return [ROOT / name for name in names if (ROOT / name).is_file()]


def test_no_tracked_file_refers_to_a_document_outside_the_project() -> None:
    offenders = []
    for path in _tracked_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary files (bags, images)
        if OUTSIDE_DOCUMENT in text:
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_every_relative_link_of_the_readme_and_docs_leads_to_a_file() -> None:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    broken = []
    for page in pages:
        for target in LINK.findall(page.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert broken == []
