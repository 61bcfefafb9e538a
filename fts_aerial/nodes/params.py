"""A node's parameters: the strict loaders' view of its command line, and declared knobs."""

from __future__ import annotations

from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from fts_aerial.core.node_params import SHARED_SECTIONS, NodeParameters
from fts_aerial.core.params import ParamsError, flatten

__all__ = ['declare', 'node_parameters', 'refuse_unknown_parameters']


def declare(node: Node, name: str, default: Any, description: str, *,
            minimum: float | None = None, maximum: float | None = None,
            read_only: bool = False, dynamic_typing: bool = False) -> Any:
    """Declare one parameter with a descriptor (and a range for scalars); return its value.

    ``dynamic_typing`` accepts a file value of another type (1000 for 1000.0): the core loader
    then checks it and names the key.
    """
    desc = ParameterDescriptor(description=description, read_only=read_only,
                               dynamic_typing=dynamic_typing)
    if minimum is not None or maximum is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(minimum if minimum is not None
                                                              else -2 ** 31),
                                               to_value=int(maximum if maximum is not None
                                                            else 2 ** 31 - 1), step=1)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(minimum if minimum is not None else -1e300),
                to_value=float(maximum if maximum is not None else 1e300), step=0.0)]
    return node.declare_parameter(name, default, desc).value


def node_parameters(node: Node, args: Sequence[str]) -> NodeParameters:
    """Everything ``args`` (``--ros-args --params-file ... -p ...``) give ``node``.

    For the strict loaders (:class:`fts_aerial.core.node_params.NodeParameters`).
    """
    return NodeParameters.from_ros_args(node.get_fully_qualified_name(), args)


def refuse_unknown_parameters(node: Node, args: Sequence[str]) -> None:
    """Stop a node given a parameter it does not declare (a misspelt knob would be ignored).

    For nodes whose parameters are all declared through :func:`declare`: every dotted name the
    files and ``-p`` overrides of ``args`` give the node must be one of its parameters
    (sections the shipped files share between nodes excepted). ParamsError names the key.
    """
    params = node_parameters(node, args)
    for name in sorted(flatten(params.values)):
        if name.split('.')[0] not in SHARED_SECTIONS and not node.has_parameter(name):
            raise ParamsError(params.source, name,
                              f'unknown key for {node.get_fully_qualified_name()}')
