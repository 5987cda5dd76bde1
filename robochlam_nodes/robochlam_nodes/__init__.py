"""robochlam: software for the flexible-oar elastic-tail swimmer rig."""

__version__ = "0.1.0"
