"""Offline analysis of recorded bags (``robochlam analyze``): conditions, residuals, report.

ROS-free: reads bags with :mod:`robochlam_nodes.bags`, predicts with
:mod:`robochlam_nodes.ehd`, compares with :mod:`robochlam_nodes.compare`.
"""

from robochlam_nodes.analysis.analyze import (
    TopicChoice,
    analyze_bag,
    summary_json,
    write_report,
)
from robochlam_nodes.analysis.conditions import (
    Condition,
    conditions_from_actuation,
    conditions_from_base_angle,
)
from robochlam_nodes.analysis.errors import AnalysisError, TailDescriptionError
from robochlam_nodes.analysis.records import (
    ConditionResult,
    ConditionSeries,
    ShapeSnapshot,
    Summary,
)
from robochlam_nodes.analysis.tail import (
    TailDescription,
    load_tail_description,
    paper_tail,
    tail_from_mapping,
)

__all__ = [
    "AnalysisError",
    "Condition",
    "ConditionResult",
    "ConditionSeries",
    "ShapeSnapshot",
    "Summary",
    "TailDescription",
    "TailDescriptionError",
    "TopicChoice",
    "analyze_bag",
    "conditions_from_actuation",
    "conditions_from_base_angle",
    "load_tail_description",
    "paper_tail",
    "summary_json",
    "tail_from_mapping",
    "write_report",
]
