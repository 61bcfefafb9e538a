"""A node's parameters as the strict loaders read them, from its ROS 2 command line.

A node started as ``ros2 run fts_aerial plant --ros-args --params-file a.yaml -p key:=value``
is given parameter files and single overrides. :class:`NodeParameters` reads the files with
:func:`fts_aerial.core.params.load_ros_parameters` (the sections that apply to the node: ``/**``,
its name with or without namespace), then the ``-p`` overrides (YAML values, as rcl reads them),
into one nested mapping; the node's frozen dataclasses are built from it by the same loaders
``fts-sim`` uses, so a missing, unknown, mistyped or out-of-range key stops the node at start-up
with one line naming the files and the key. No rclpy here: ``fts-bringup`` checks every node's
parameters the same way before it starts anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from fts_aerial.core.params import ParamsError, deep_merge, Fields, load_ros_parameters

__all__ = ['NodeParameters', 'SHARED_SECTIONS', 'ROS_KEYS']

#: sections the shipped files give to several nodes (``/**``): a node that does not read one
#: of them ignores it; any other key it does not read is refused
SHARED_SECTIONS = frozenset({'vehicle', 'gains', 'estimator', 'scenario'})
#: rclpy's own parameters, which every node takes (``use_sim_time``: follow /clock)
ROS_KEYS = frozenset({'use_sim_time'})


def _ros_args(argv: Sequence[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """(params files, [(name, value text)]) of the ``--ros-args`` parts of ``argv``."""
    files: list[str] = []
    overrides: list[tuple[str, str]] = []
    in_ros = False
    it = iter(argv)
    for arg in it:
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file':
            files.append(next(it, ''))
        elif in_ros and arg in ('-p', '--param'):
            text = next(it, '')
            name, sep, value = text.partition(':=')
            if not sep:
                raise ParamsError('command line', text, 'a -p override is NAME:=VALUE')
            overrides.append((name, value))
    return files, overrides


def _nest(name: str, value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    cur = out
    parts = name.split('.')
    for part in parts[:-1]:
        cur = cur.setdefault(part, {})
    cur[parts[-1]] = value
    return out


@dataclass
class NodeParameters:
    """Every parameter given to one node (files in order, then overrides), nested."""

    node: str
    values: dict[str, Any]
    files: tuple[str, ...] = ()
    overridden: tuple[str, ...] = ()
    _read: set[str] = field(default_factory=set)

    @classmethod
    def from_files(cls, node: str, files: Iterable[str | Path],
                   overrides: Mapping[str, Any] | Iterable[tuple[str, Any]] = ()
                   ) -> 'NodeParameters':
        """The files' sections for ``node`` merged in order, then the overrides.

        An override is a value, or the text of a ``-p`` value (read as YAML).
        """
        values: dict[str, Any] = {}
        names = []
        for file in files:
            try:
                deep_merge(values, load_ros_parameters(file, node))
            except ParamsError as exc:
                if 'no section applies' not in exc.why:
                    raise
            names.append(str(file))
        items = overrides.items() if isinstance(overrides, Mapping) else overrides
        over = []
        for name, value in items:
            if isinstance(value, str):
                try:
                    value = yaml.safe_load(value) if value != '' else ''
                except yaml.YAMLError as exc:
                    raise ParamsError(f'node {node} parameters', name,
                                      f'override is not valid YAML: {exc}') from exc
            deep_merge(values, _nest(name, value))
            over.append(name)
        return cls(node, values, tuple(names), tuple(over))

    @classmethod
    def from_ros_args(cls, node: str, argv: Sequence[str]) -> 'NodeParameters':
        """What ``--ros-args --params-file F -p NAME:=VALUE`` in ``argv`` give ``node``."""
        files, overrides = _ros_args(argv)
        return cls.from_files(node, files, overrides)

    @property
    def source(self) -> str:
        """Where the values come from, for error messages."""
        where = ', '.join(self.files) if self.files else 'no parameter file'
        if self.overridden:
            where += ' and -p ' + ', '.join(self.overridden)
        return f'node {self.node} parameters ({where})'

    def has(self, name: str) -> bool:
        """Whether the top-level key ``name`` was given."""
        return name in self.values

    def section(self, name: str) -> dict[str, Any]:
        """The mapping under top-level key ``name`` (required)."""
        self._read.add(name)
        if name not in self.values:
            raise ParamsError(self.source, name, 'missing (no parameter file gives it)')
        value = self.values[name]
        if not isinstance(value, dict):
            raise ParamsError(self.source, name, 'must be a mapping')
        return value

    def mapping(self, names: Iterable[str]) -> dict[str, Any]:
        """The top-level keys ``names`` that were given, as a mapping (marked read)."""
        names = set(names)
        self._read.update(names)
        return {k: v for k, v in self.values.items() if k in names}

    def fields(self, names: Iterable[str]) -> Fields:
        """A strict accessor over the top-level keys ``names`` (those given)."""
        names = set(names)
        self._read.update(names)
        return Fields({k: v for k, v in self.values.items() if k in names}, self.source, '')

    @property
    def use_sim_time(self) -> bool:
        """rclpy's ``use_sim_time`` as given (False when not): a bool, else a ParamsError."""
        value = self.values.get('use_sim_time', False)
        if not isinstance(value, bool):
            raise ParamsError(self.source, 'use_sim_time', f'expected true or false, got '
                              f'{value!r}')
        return value

    def finish(self) -> None:
        """Refuse any top-level key the node did not read (shared sections excepted).

        rclpy's own keys (:data:`ROS_KEYS`) are the node's; ``use_sim_time`` must be a bool.
        """
        self.use_sim_time  # noqa: B018 -- checked
        unknown = sorted(set(self.values) - self._read - SHARED_SECTIONS - ROS_KEYS)
        if unknown:
            raise ParamsError(self.source, unknown[0], f'unknown key for {self.node}')
