"""Offline analysis of recorded bags (``robochlam analyze``): conditions, residuals, report.

ROS-free: reads bags with :mod:`robochlam_nodes.bags`, predicts with
:mod:`robochlam_nodes.ehd`, compares with :mod:`robochlam_nodes.compare`.
"""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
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

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "AnalysisError": "robochlam_nodes.analysis.errors",
    "Condition": "robochlam_nodes.analysis.conditions",
    "ConditionResult": "robochlam_nodes.analysis.records",
    "ConditionSeries": "robochlam_nodes.analysis.records",
    "ShapeSnapshot": "robochlam_nodes.analysis.records",
    "Summary": "robochlam_nodes.analysis.records",
    "TailDescription": "robochlam_nodes.analysis.tail",
    "TailDescriptionError": "robochlam_nodes.analysis.errors",
    "TopicChoice": "robochlam_nodes.analysis.analyze",
    "analyze_bag": "robochlam_nodes.analysis.analyze",
    "conditions_from_actuation": "robochlam_nodes.analysis.conditions",
    "conditions_from_base_angle": "robochlam_nodes.analysis.conditions",
    "load_tail_description": "robochlam_nodes.analysis.tail",
    "paper_tail": "robochlam_nodes.analysis.tail",
    "summary_json": "robochlam_nodes.analysis.analyze",
    "tail_from_mapping": "robochlam_nodes.analysis.tail",
    "write_report": "robochlam_nodes.analysis.analyze",
}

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


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
