"""Typed, frozen parameter objects and their loaders.

Parameter files are ROS 2 parameter YAML (``/node: ros__parameters:``) so that the live nodes
(``--ros-args --params-file``) and the offline simulator read the same files. A file may hold
several node sections; ``/**`` applies to every node. Nested mappings are ROS 2 dotted names
(``ftdo.alpha_chi``).

Every loader is strict: a missing key, an unknown key, a wrong type or a physically meaningless
value raises :class:`ParamsError` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

__all__ = [
    'ParamsError',
    'VehicleParams',
    'ControllerGains',
    'ObserverGains',
    'Switching',
    'Fields',
    'deep_merge',
    'flatten',
    'load_ros_parameters',
    'vehicle_from_mapping',
    'gains_from_mapping',
]

Vec3 = tuple[float, float, float]


class ParamsError(ValueError):
    """A parameter file or mapping is invalid; the message names the file and the key."""

    def __init__(self, source: str, key: str, why: str) -> None:
        self.source = source
        self.key = key
        self.why = why
        super().__init__(f'{source}: {key}: {why}')


# --------------------------------------------------------------------------------------------
# reading ROS 2 parameter YAML


def load_ros_parameters(path: str | Path, node: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 parameter file and return the merged ``ros__parameters`` of ``node``.

    Sections apply in file order: ``/**`` first, then ``node`` itself (with or without its
    namespace). With ``node=None`` every section is merged. Nested mappings are kept nested.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamsError(source, '<file>', f'cannot read: {exc.strerror}') from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamsError(source, '<file>', f'not valid YAML: {exc}') from exc
    if not isinstance(doc, dict) or not doc:
        raise ParamsError(source, '<file>', 'expected a mapping of node names to ros__parameters')
    merged: dict[str, Any] = {}
    matched = False
    for section, body in doc.items():
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            raise ParamsError(source, str(section), 'section has no ros__parameters mapping')
        params = body['ros__parameters']
        if not isinstance(params, dict):
            raise ParamsError(source, f'{section}.ros__parameters', 'must be a mapping')
        if node is None or _section_applies(str(section), node):
            deep_merge(merged, params)
            matched = True
    if not matched:
        raise ParamsError(source, '<file>', f'no section applies to node {node!r}')
    return merged


def _section_applies(section: str, node: str) -> bool:
    section = section.strip()
    if section in ('/**', '**'):
        return True
    short = node.rsplit('/', 1)[-1]
    return section.lstrip('/') in (node.lstrip('/'), short) or section.endswith('/' + short)


def deep_merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    """Merge ``new`` into ``into`` in place; nested mappings are merged key by key."""
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            deep_merge(into[key], value)
        else:
            into[key] = value


def flatten(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mapping -> ROS 2 dotted names (``{'a': {'b': 1}}`` -> ``{'a.b': 1}``)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


class Fields:
    """Strict accessor over one mapping: every key must be used exactly once."""

    def __init__(self, mapping: Mapping[str, Any], source: str, prefix: str) -> None:
        if not isinstance(mapping, Mapping):
            raise ParamsError(source, prefix.rstrip('.') or '<root>', 'must be a mapping')
        self._map = dict(mapping)
        self._used: set[str] = set()
        self.source = source
        self.prefix = prefix

    def key(self, name: str) -> str:
        return self.prefix + name

    def raw(self, name: str) -> Any:
        if name not in self._map:
            raise ParamsError(self.source, self.key(name), 'missing')
        self._used.add(name)
        return self._map[name]

    def has(self, name: str) -> bool:
        return name in self._map

    def number(self, name: str, *, minimum: float | None = None, positive: bool = False,
               maximum: float | None = None) -> float:
        value = self.raw(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(self.source, self.key(name),
                              f'expected a number, got {type(value).__name__} {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise ParamsError(self.source, self.key(name), f'must be finite, got {value}')
        if positive and value <= 0.0:
            raise ParamsError(self.source, self.key(name), f'must be > 0, got {value}')
        if minimum is not None and value < minimum:
            raise ParamsError(self.source, self.key(name), f'must be >= {minimum}, got {value}')
        if maximum is not None and value > maximum:
            raise ParamsError(self.source, self.key(name), f'must be <= {maximum}, got {value}')
        return value

    def vector(self, name: str, length: int | None, *, positive: bool = False
               ) -> tuple[float, ...]:
        value = self.raw(name)
        if not isinstance(value, (list, tuple)) or (length is not None and len(value) != length):
            raise ParamsError(self.source, self.key(name),
                              f'expected a list of {length or "any number of"} numbers')
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, (int, float)) \
                    or not math.isfinite(float(item)):
                raise ParamsError(self.source, f'{self.key(name)}[{i}]',
                                  f'expected a finite number, got {item!r}')
            if positive and float(item) <= 0.0:
                raise ParamsError(self.source, f'{self.key(name)}[{i}]',
                                  f'must be > 0, got {item}')
            out.append(float(item))
        return tuple(out)

    def string(self, name: str, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name)
        if not isinstance(value, str):
            raise ParamsError(self.source, self.key(name), f'expected a string, got {value!r}')
        if choices is not None and value not in choices:
            raise ParamsError(self.source, self.key(name),
                              f'must be one of {", ".join(choices)}, got {value!r}')
        return value

    def boolean(self, name: str) -> bool:
        value = self.raw(name)
        if not isinstance(value, bool):
            raise ParamsError(self.source, self.key(name), f'expected true or false, got '
                              f'{value!r}')
        return value

    def sub(self, name: str) -> 'Fields':
        return Fields(self.raw(name), self.source, self.key(name) + '.')

    def finish(self) -> None:
        unknown = sorted(set(self._map) - self._used)
        if unknown:
            raise ParamsError(self.source, self.key(unknown[0]), 'unknown key')


# --------------------------------------------------------------------------------------------
# vehicle


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadrotor with its cable-suspended payload (paper Table I).

    Attributes:
        mass_quad_kg: M, multirotor mass [kg].
        mass_payload_kg: m, payload mass [kg].
        cable_length_m: l, cable length [m].
        gravity_m_s2: g [m/s^2].
        inertia_kg_m2: J, 3x3 body inertia (FLU body frame) [kg m^2], row-major tuple.
        arm_length_m: d, half the motor-to-motor distance of the X frame [m] (Remark 2).
        thrust_coeff: c_T, rotor thrust per squared speed [N/(rad/s)^2].
        torque_coeff: c_tau, rotor drag torque per squared speed [N m/(rad/s)^2].
        motor_speed_min_rad_s: lower bound of each motor speed [rad/s].
        motor_speed_max_rad_s: upper bound of each motor speed [rad/s].
        propeller_radius_m: H of Remark 2, the healthy blade radius [m], or None where the
            vehicle file gives none; a cut of Delta H metres is the damage fraction
            Delta H / H.
    """

    mass_quad_kg: float
    mass_payload_kg: float
    cable_length_m: float
    gravity_m_s2: float
    inertia_kg_m2: tuple[Vec3, Vec3, Vec3]
    arm_length_m: float
    thrust_coeff: float
    torque_coeff: float
    motor_speed_min_rad_s: float
    motor_speed_max_rad_s: float
    propeller_radius_m: float | None = None

    @property
    def total_mass_kg(self) -> float:
        """M + m [kg]."""
        return self.mass_quad_kg + self.mass_payload_kg

    @property
    def inertia(self) -> np.ndarray:
        """J as a (3, 3) array [kg m^2]."""
        return np.array(self.inertia_kg_m2, dtype=float)

    @property
    def hover_thrust_n(self) -> float:
        """(M + m) g [N], the thrust that holds the system still."""
        return self.total_mass_kg * self.gravity_m_s2

    @property
    def max_thrust_n(self) -> float:
        """4 c_T w_max^2 [N], the thrust of four healthy rotors at full speed."""
        return 4.0 * self.thrust_coeff * self.motor_speed_max_rad_s ** 2


def vehicle_from_mapping(mapping: Mapping[str, Any], source: str = '<mapping>',
                         prefix: str = 'vehicle.') -> VehicleParams:
    """Build :class:`VehicleParams` from the ``vehicle`` mapping of a parameter file."""
    f = Fields(mapping, source, prefix)
    if f.has('inertia_diag_kg_m2') == f.has('inertia_kg_m2'):
        raise ParamsError(source, prefix + 'inertia_diag_kg_m2',
                          'give exactly one of inertia_diag_kg_m2 [3] or inertia_kg_m2 [9]')
    if f.has('inertia_diag_kg_m2'):
        diag = f.vector('inertia_diag_kg_m2', 3, positive=True)
        inertia = np.diag(diag)
        inertia_key = prefix + 'inertia_diag_kg_m2'
    else:
        inertia = np.array(f.vector('inertia_kg_m2', 9)).reshape(3, 3)
        inertia_key = prefix + 'inertia_kg_m2'
    if not np.allclose(inertia, inertia.T, atol=1e-12) or np.min(np.linalg.eigvalsh(inertia)) <= 0:
        raise ParamsError(source, inertia_key, 'inertia must be symmetric positive definite')
    params = VehicleParams(
        mass_quad_kg=f.number('mass_quad_kg', positive=True),
        mass_payload_kg=f.number('mass_payload_kg', positive=True),
        cable_length_m=f.number('cable_length_m', positive=True),
        gravity_m_s2=f.number('gravity_m_s2', positive=True),
        inertia_kg_m2=tuple(tuple(float(v) for v in row) for row in inertia),  # type: ignore
        arm_length_m=f.number('arm_length_m', positive=True),
        thrust_coeff=f.number('thrust_coeff', positive=True),
        torque_coeff=f.number('torque_coeff', positive=True),
        motor_speed_min_rad_s=f.number('motor_speed_min_rad_s', minimum=0.0),
        motor_speed_max_rad_s=f.number('motor_speed_max_rad_s', positive=True),
        propeller_radius_m=f.number('propeller_radius_m', positive=True)
        if f.has('propeller_radius_m') else None,
    )
    if params.motor_speed_max_rad_s <= params.motor_speed_min_rad_s:
        raise ParamsError(source, prefix + 'motor_speed_max_rad_s',
                          'must be greater than motor_speed_min_rad_s')
    if params.max_thrust_n <= params.hover_thrust_n:
        raise ParamsError(source, prefix + 'motor_speed_max_rad_s',
                          f'four rotors at full speed give {params.max_thrust_n:.2f} N, less than '
                          f'the hover thrust {params.hover_thrust_n:.2f} N')
    radius = params.propeller_radius_m
    if radius is not None and not 2.0 * radius < math.sqrt(2.0) * params.arm_length_m:
        # adjacent rotors of the X frame are sqrt(2) d apart
        raise ParamsError(source, prefix + 'propeller_radius_m',
                          f'{radius} m propellers of adjacent rotors, '
                          f'{math.sqrt(2.0) * params.arm_length_m:.3f} m apart, would overlap')
    f.finish()
    return params


# --------------------------------------------------------------------------------------------
# gains


class Switching(StrEnum):
    """sw(s) in (14) and (16): the paper's sgn(s), or tanh(k s) as in its experiments (IV-B).

    The values are what a parameter file says (``ftdo.switching: tanh``); a member compares
    and prints as that string.
    """

    SGN = 'sgn'
    TANH = 'tanh'


@dataclass(frozen=True)
class ObserverGains:
    """FTDO gains, (9)-(16).

    ``eta_kappa_*`` is the sum eta_d + kappa_d of (14) and (16) (only the sum enters the
    observer). ``switching`` selects sgn or tanh(k s) in (14) and (16); the experiments use tanh
    with k = 10 (paper Sec. IV-B). A string is taken as the :class:`Switching` of that value.
    """

    c_alpha_chi: Vec3
    c_beta_chi: Vec3
    alpha_chi: float
    beta_chi: float
    eta_kappa_chi: Vec3
    c_alpha_omega: Vec3
    c_beta_omega: Vec3
    alpha_omega: float
    beta_omega: float
    eta_kappa_omega: Vec3
    switching: Switching = Switching.TANH
    switching_gain: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'switching', Switching(self.switching))


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the outer loop (35), inner loop (37) and the observer.

    Attributes:
        kp: K_p diagonal of (35) [N].
        kd: K_d diagonal of (35) [N].
        vartheta: enhanced-coupling weight of (24) [m].
        k_r: k_R of (37) [N m].
        k_omega: k_Omega of (37) [N m s].
        yaw_desired_rad: psi_d used for r_1a = [cos psi_d, sin psi_d, 0] [rad].
        omega_d_filter_s: time constant of the low-pass on the differentiated R_d [s].
        rate_hz: control rate [Hz].
        observer: FTDO gains.
    """

    kp: Vec3
    kd: Vec3
    vartheta: float
    k_r: float
    k_omega: float
    yaw_desired_rad: float
    omega_d_filter_s: float
    rate_hz: float
    observer: ObserverGains


def gains_from_mapping(mapping: Mapping[str, Any], source: str = '<mapping>',
                       prefix: str = 'gains.') -> ControllerGains:
    """Build :class:`ControllerGains` from the ``gains`` mapping of a parameter file."""
    f = Fields(mapping, source, prefix)
    o = f.sub('ftdo')
    observer = ObserverGains(
        c_alpha_chi=o.vector('c_alpha_chi', 3, positive=True),  # type: ignore[arg-type]
        c_beta_chi=o.vector('c_beta_chi', 3, positive=True),  # type: ignore[arg-type]
        alpha_chi=_exponent(o, 'alpha_chi', below_one=True),
        beta_chi=_exponent(o, 'beta_chi', below_one=False),
        eta_kappa_chi=o.vector('eta_kappa_chi', 3, positive=True),  # type: ignore[arg-type]
        c_alpha_omega=o.vector('c_alpha_omega', 3, positive=True),  # type: ignore[arg-type]
        c_beta_omega=o.vector('c_beta_omega', 3, positive=True),  # type: ignore[arg-type]
        alpha_omega=_exponent(o, 'alpha_omega', below_one=True),
        beta_omega=_exponent(o, 'beta_omega', below_one=False),
        eta_kappa_omega=o.vector('eta_kappa_omega', 3, positive=True),  # type: ignore[arg-type]
        switching=Switching(o.string('switching', tuple(Switching))),
        switching_gain=o.number('switching_gain', positive=True),
    )
    o.finish()
    gains = ControllerGains(
        kp=f.vector('kp', 3, positive=True),  # type: ignore[arg-type]
        kd=f.vector('kd', 3, positive=True),  # type: ignore[arg-type]
        vartheta=f.number('vartheta', positive=True),
        k_r=f.number('k_r', positive=True),
        k_omega=f.number('k_omega', positive=True),
        yaw_desired_rad=f.number('yaw_desired_rad'),
        omega_d_filter_s=f.number('omega_d_filter_s', positive=True),
        rate_hz=f.number('rate_hz', positive=True, maximum=1000.0),
        observer=observer,
    )
    f.finish()
    return gains


def _exponent(f: Fields, name: str, *, below_one: bool) -> float:
    value = f.number(name, positive=True)
    if below_one and not value < 1.0:
        raise ParamsError(f.source, f.key(name), f'must lie in (0, 1), got {value}')
    if not below_one and not value > 1.0:
        raise ParamsError(f.source, f.key(name), f'must be > 1, got {value}')
    return value
