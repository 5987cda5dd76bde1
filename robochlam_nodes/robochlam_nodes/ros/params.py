"""ROS parameters bound to one validated configuration dataclass per node.

A node describes its parameters once, as a frozen dataclass whose fields carry
:func:`param` metadata. :class:`ParameterBinding` declares them with descriptors (description,
range), builds the dataclass from the declared values, and validates every later change through
the dataclass itself: a rejected value answers ``successful=False`` with the dataclass's reason and
the old value stays.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from robochlam_nodes.ehd.scene import PAPER_LENGTH_M, PAPER_STIFFNESS_N_M2, PAPER_XI_PERP_PA_S
from robochlam_nodes.errors import RobochlamError
from robochlam_nodes.settings import SettingError, param, parameter_name

__all__ = ["ParameterBinding", "TailParams", "param"]

T = TypeVar("T")


#: Physical ranges of the tail and fluid parameters, shared by every node that declares them.
#: The paper's tails are 2-20 cm long with A ~ 6e-4 to 1.3e-3 N m^2 in silicone oil (xi_perp
#: 6.82 Pa s); the ranges leave a factor of about 100-1000 around them for other tails and
#: oils, and refuse values no such rig has (a 999 N m^2 tail is a steel bar).
LENGTH_RANGE_M = (0.01, 1.0)
STIFFNESS_RANGE_N_M2 = (1e-6, 0.1)
DRAG_RANGE_PA_S = (0.01, 1000.0)


@dataclasses.dataclass(frozen=True, slots=True)
class TailParams:
    """The tail's L and A and the fluid's xi_perp: the one home of these parameters.

    Every node that needs them (actuator, model, estimator) derives its parameter dataclass
    from this one, so they share names, units and ranges; config/robochlam.yaml sets their
    values once for all nodes under the ``/**:`` key.
    """

    length_m: float = dataclasses.field(
        default=PAPER_LENGTH_M, metadata=param("tail length L [m]", *LENGTH_RANGE_M)
    )
    stiffness_n_m2: float = dataclasses.field(
        default=PAPER_STIFFNESS_N_M2,
        metadata=param("bending stiffness A [N m^2]", *STIFFNESS_RANGE_N_M2),
    )
    xi_perp_pa_s: float = dataclasses.field(
        default=PAPER_XI_PERP_PA_S,
        metadata=param("normal drag coefficient [Pa s]", *DRAG_RANGE_PA_S),
    )


def _descriptor(field: dataclasses.Field, default: Any) -> ParameterDescriptor:
    meta = field.metadata.get("ros", {})
    descriptor = ParameterDescriptor(
        description=meta.get("description", field.name), read_only=meta.get("read_only", False)
    )
    low, high = meta.get("low"), meta.get("high")
    if low is not None and isinstance(default, bool):
        raise TypeError(f"{field.name}: a bool parameter takes no range")
    if low is not None and isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
    elif low is not None and isinstance(default, float):
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
        ]
    return descriptor


def _from_ros(value: Any, default: Any) -> Any:
    # Arrays arrive as array.array or list; the dataclasses hold tuples.
    if isinstance(default, tuple):
        return tuple(value)
    return value


class ParameterBinding(Generic[T]):
    """The live, validated configuration of a node.

    A field whose default is itself a dataclass (a device's settings, ``robochlam_nodes.settings``)
    is a group: each of its fields is a parameter of its own, under its parameter name, and a
    change replaces the group with the dataclass rebuilt (so its checks run too).

    Attributes:
        value: The current configuration (replaced, never mutated, on every accepted change).
    """

    def __init__(
        self,
        node: Node,
        config_type: type[T],
        on_change: Callable[[T], None] | None = None,
    ) -> None:
        if not dataclasses.is_dataclass(config_type):
            raise TypeError(f"{config_type!r} is not a dataclass")
        self._node = node
        self._on_change = on_change
        defaults = config_type()
        #: parameter name -> (group field or None, field)
        self._params: dict[str, tuple[str | None, dataclasses.Field]] = {}
        values: dict[str, Any] = {}
        for field in dataclasses.fields(config_type):
            default = getattr(defaults, field.name)
            if dataclasses.is_dataclass(default):
                members = {}
                for member in dataclasses.fields(default):
                    name = parameter_name(member)
                    if name in self._params:
                        raise TypeError(f"{config_type.__name__}: parameter {name} twice")
                    self._params[name] = (field.name, member)
                    members[member.name] = self._declare(
                        name, member, getattr(default, member.name))
                values[field.name] = _build(type(default), members, self._group_names(field.name))
            else:
                if field.name in self._params:
                    raise TypeError(f"{config_type.__name__}: parameter {field.name} twice")
                self._params[field.name] = (None, field)
                values[field.name] = self._declare(field.name, field, default)
        # A bad value from a params file fails the node at start-up, with the dataclass's reason.
        self.value: T = config_type(**values)
        node.add_on_set_parameters_callback(self._on_set)

    def _declare(self, name: str, field: dataclasses.Field, default: Any) -> Any:
        ros_default = list(default) if isinstance(default, tuple) else default
        declared = self._node.declare_parameter(name, ros_default, _descriptor(field, default))
        return _from_ros(declared.value, default)

    def _group_names(self, group: str) -> dict[str, str]:
        return {f.name: name for name, (g, f) in self._params.items() if g == group}

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        top: dict[str, Any] = {}
        groups: dict[str, dict[str, Any]] = {}
        for p in parameters:
            if p.name not in self._params:
                continue
            group, field = self._params[p.name]
            if group is None:
                top[field.name] = _from_ros(p.value, getattr(self.value, field.name))
            else:
                current = getattr(getattr(self.value, group), field.name)
                groups.setdefault(group, {})[field.name] = _from_ros(p.value, current)
        if not top and not groups:
            return SetParametersResult(successful=True)
        try:
            for group, changes in groups.items():
                top[group] = _build(
                    type(getattr(self.value, group)), changes, self._group_names(group),
                    base=getattr(self.value, group),
                )
            candidate = dataclasses.replace(self.value, **top)  # type: ignore[type-var]
        except (ValueError, TypeError, RobochlamError) as error:
            self._node.get_logger().warning(f"parameter change rejected: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        self.value = candidate
        if self._on_change is not None:
            self._on_change(candidate)
        return SetParametersResult(successful=True)


def _build(kind: type, values: dict[str, Any], names: dict[str, str], base: Any = None) -> Any:
    """A settings group built (or ``base`` changed) from its values.

    Its errors name the parameter (``motor_port``), not the field (``port``).
    """
    try:
        return kind(**values) if base is None else dataclasses.replace(base, **values)
    except SettingError as error:
        raise ValueError(error.named(names.get(error.key, error.key))) from None


class _ParamsLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e-3`` as a float as rcl does (YAML 1.1 reads a str)."""


_ParamsLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_params_value(text: str) -> Any:
    """A ``-p name:=value`` value as rcl types it (YAML: ``0.3`` float, ``true`` bool)."""
    return yaml.load(text, Loader=_ParamsLoader)


def load_params_file(path: Path) -> dict[str, Any]:
    """A ROS params file as a mapping of node keys (empty for an empty file).

    Raises:
        ValueError: When the file is not a mapping of node names.
    """
    data = yaml.load(path.read_text(encoding="utf-8"), Loader=_ParamsLoader)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a params file is a mapping of node names")
    return data


def _key_pattern(key: str) -> re.Pattern[str]:
    # rcl's node keys: '/**' any number of name tokens, '*' one token; a key without its
    # leading slash means the same name with it.
    key = key if key.startswith("/") else "/" + key
    parts = []
    for token in key.split("/")[1:]:
        parts.append({"**": "(?:/[^/]+)*", "*": "/[^/]+"}.get(token, "/" + re.escape(token)))
    return re.compile("".join(parts) or "/")


def _wildcard(key: str) -> bool:
    return "*" in key


def resolve_node_parameters(
    layers: Sequence[Mapping[str, Any]], node_names: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """The parameters each node gets from params-file layers, the later layer winning.

    rcl merges every params file and ``-p`` rule into one list of node keys, in the order
    each key first appears, and rclpy applies a node's matching keys in that order: a ``-p``
    value joins the ``/**`` key, which config/robochlam.yaml opens first, so that file's
    ``/robochlam/actuator`` entry, applied after it, beat ``-p amplitude_rad:=0.3`` (and a later
    file's ``/**`` entry). Resolved here, layer by layer (within one layer the wildcard keys
    first, then the node's own key), with each node handed its own key only, the last layer
    wins whatever the order of the keys.

    Args:
        layers: Params-file mappings (``{node key: {ros__parameters: {...}}}``), lowest
            precedence first.
        node_names: Fully qualified node names (``/robochlam/actuator``).

    Returns:
        Fully qualified node name -> {parameter: value} (nodes no layer names are absent).
    """
    out: dict[str, dict[str, Any]] = {}
    for layer in layers:
        keys = sorted(layer, key=lambda k: not _wildcard(str(k)))  # stable: wildcards first
        for key in keys:
            body = layer[key]
            values = body.get("ros__parameters") if isinstance(body, dict) else None
            if not isinstance(values, dict):
                continue
            pattern = _key_pattern(str(key))
            for name in node_names:
                if pattern.fullmatch(name):
                    out.setdefault(name, {}).update(values)
    return out
