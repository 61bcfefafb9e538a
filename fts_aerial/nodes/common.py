"""What every node shares.

QoS from the topic contract, typed parameter declaration, diagnostics, and the entry-point
wrapper (spin, clean shutdown on SIGINT/SIGTERM).
"""

from __future__ import annotations

import gc
import math
import sys
import time
from typing import Any, Callable, Sequence

import rclpy
import rclpy.signals
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fts_aerial import realtime
from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.timing import NS
from fts_aerial.core.params import (ControllerGains, ParamsError, VehicleParams, flatten,
                                    gains_from_mapping, vehicle_from_mapping)
from fts_aerial.nodes.executor import NeverExecutes, make_executor
from fts_aerial.topics import TOPICS, QosSpec
from msg_adapters.ros import AdapterError, diagnostics_msg

__all__ = ['message_type', 'qos_profile', 'topic_qos', 'declare', 'node_parameters',
           'refuse_unknown_parameters', 'opened', 'declare_tree', 'vehicle_parameters',
           'gains_parameters', 'Diagnostics', 'run', 'unflatten', 'now_ns', 'RateMeter',
           'WindowStats', 'make_executor', 'CdrInputs', 'PolledSubscription', 'Deadline']


def message_type(type_name: str) -> Any:
    """Resolve 'geometry_msgs/msg/PoseStamped' to its Python message class.

    ImportError, AttributeError or ValueError when there is none.
    """
    import importlib
    pkg, kind, name = type_name.split('/')
    if kind != 'msg':
        raise ValueError(f'{type_name} is not a message type')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def qos_profile(spec: QosSpec, depth: int | None = None) -> QoSProfile:
    """rclpy QoS from a :class:`QosSpec` (optionally with a deeper history)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth if depth is not None else spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
        else DurabilityPolicy.VOLATILE)


def topic_qos(name: str, depth: int | None = None) -> QoSProfile:
    """The contract QoS of topic ``name``."""
    return qos_profile(TOPICS[name].qos, depth)


def now_ns(node: Node) -> int:
    """The node clock now [ns]."""
    return node.get_clock().now().nanoseconds


def poll_for(wait_ns: int) -> None:
    """Busy-wait ``wait_ns`` [ns] on the system clock (nothing if <= 0).

    For waits below a millisecond: a sleep ends 0.1-0.5 ms late here and leaves the process's
    caches cold for what follows. Relative, so it holds when the node clock is sim time.
    """
    deadline = time.time_ns() + wait_ns
    while time.time_ns() < deadline:
        pass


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
    from fts_aerial.core.node_params import SHARED_SECTIONS
    params = node_parameters(node, args)
    for name in sorted(flatten(params.values)):
        if name.split('.')[0] not in SHARED_SECTIONS and not node.has_parameter(name):
            raise ParamsError(params.source, name,
                              f'unknown key for {node.get_fully_qualified_name()}')


def opened(node_type: Callable[[Sequence[str]], Any]) -> Callable[[Sequence[str]], Node]:
    """A :func:`run` factory: construct the node from the command line, then ``open()`` it.

    Constructors declare parameters and entities only; ``open()`` opens the node's files,
    sockets and threads (and returns the node). A node whose ``open()`` fails is destroyed.
    """
    def factory(args: Sequence[str]) -> Node:
        node = node_type(args)
        try:
            return node.open()
        except BaseException:
            node.destroy_node()
            raise
    return factory


def unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    """ROS 2 dotted names -> nested mapping (``{'a.b': 1}`` -> ``{'a': {'b': 1}}``)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        cur = out
        parts = key.split('.')
        for part in parts[:-1]:
            cur = cur.setdefault(part, {})
        cur[parts[-1]] = list(value) if isinstance(value, (list, tuple)) or \
            type(value).__name__ == 'array' else value
    return out


def declare_tree(node: Node, prefix: str, template: dict[str, Any], docs: dict[str, str]
                 ) -> dict[str, Any]:
    """Declare ``prefix.<key>`` for every key of a nested template; return the values, nested.

    The template gives types (its values are placeholders); a parameter the files do not set
    keeps the placeholder and the core loader then reports it with its name.
    """
    flat_template = flatten(template)
    values: dict[str, Any] = {}
    for key, default in flat_template.items():
        full = f'{prefix}.{key}'
        values[key] = declare(node, full, default, docs.get(key, full), dynamic_typing=True)
    return unflatten(values)


_VEHICLE_TEMPLATE: dict[str, Any] = {
    'mass_quad_kg': float('nan'), 'mass_payload_kg': float('nan'),
    'cable_length_m': float('nan'), 'gravity_m_s2': 9.8,
    'inertia_diag_kg_m2': [float('nan')] * 3, 'arm_length_m': float('nan'),
    'thrust_coeff': float('nan'), 'torque_coeff': float('nan'),
    'motor_speed_min_rad_s': 0.0, 'motor_speed_max_rad_s': float('nan')}

_GAINS_TEMPLATE: dict[str, Any] = {
    'kp': [float('nan')] * 3, 'kd': [float('nan')] * 3, 'vartheta': float('nan'),
    'k_r': float('nan'), 'k_omega': float('nan'), 'yaw_desired_rad': 0.0,
    'omega_d_filter_s': 0.04, 'rate_hz': 100.0,
    'ftdo': {'c_alpha_chi': [float('nan')] * 3, 'c_beta_chi': [float('nan')] * 3,
             'alpha_chi': 0.5, 'beta_chi': 2.0, 'eta_kappa_chi': [float('nan')] * 3,
             'c_alpha_omega': [float('nan')] * 3, 'c_beta_omega': [float('nan')] * 3,
             'alpha_omega': 0.5, 'beta_omega': 2.0, 'eta_kappa_omega': [float('nan')] * 3,
             'switching': 'tanh', 'switching_gain': 10.0}}


def _source(node: Node) -> str:
    return f'node {node.get_fully_qualified_name()} parameters'


def vehicle_parameters(node: Node) -> VehicleParams:
    """Declare ``vehicle.*`` and build :class:`VehicleParams` (ParamsError names the key)."""
    values = declare_tree(node, 'vehicle', _VEHICLE_TEMPLATE, {
        'mass_quad_kg': 'M, multirotor mass [kg]', 'mass_payload_kg': 'm, payload mass [kg]',
        'cable_length_m': 'l, cable length [m]', 'inertia_diag_kg_m2': 'J diagonal [kg m^2]',
        'arm_length_m': 'd, half motor-to-motor distance [m]',
        'thrust_coeff': 'c_T [N/(rad/s)^2]', 'torque_coeff': 'c_tau [N m/(rad/s)^2]'})
    return vehicle_from_mapping(values, _source(node))


def gains_parameters(node: Node) -> ControllerGains:
    """Declare ``gains.*`` and build :class:`ControllerGains`."""
    values = declare_tree(node, 'gains', _GAINS_TEMPLATE, {
        'kp': 'K_p of (35) [N]', 'kd': 'K_d of (35) [N]', 'vartheta': 'vartheta of (24) [m]',
        'k_r': 'k_R of (37)', 'k_omega': 'k_Omega of (37)', 'rate_hz': 'control rate [Hz]'})
    return gains_from_mapping(values, _source(node))


class RateMeter:
    """Counts events and reports the rate over the last report period."""

    def __init__(self) -> None:
        self.total = 0
        self._since = 0
        self._t0 = time.monotonic()

    def tick(self, n: int = 1) -> None:
        """Count ``n`` events."""
        self.total += n
        self._since += n

    def rate_hz(self) -> float:
        """Events per second since the last call."""
        t = time.monotonic()
        rate = self._since / max(t - self._t0, 1e-9)
        self._since = 0
        self._t0 = t
        return rate


class WindowStats:
    """Samples collected between two diagnostics reports, summarised as p50 / p99 / max."""

    def __init__(self, limit: int = 10_000) -> None:
        self._values: list[float] = []
        self._limit = limit

    def add(self, value: float) -> None:
        """One sample (beyond ``limit`` samples in a window the oldest are dropped)."""
        self._values.append(value)
        if len(self._values) > self._limit:
            del self._values[:len(self._values) - self._limit]

    def summary(self, prefix: str) -> dict[str, float]:
        """``{prefix}_p50``, ``_p99`` and ``_max`` of the window (NaN if empty); then reset."""
        values = sorted(self._values)
        self._values = []
        if not values:
            nan = float('nan')
            return {f'{prefix}_p50': nan, f'{prefix}_p99': nan, f'{prefix}_max': nan}

        def pct(q: float) -> float:
            return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]
        return {f'{prefix}_p50': pct(0.5), f'{prefix}_p99': pct(0.99),
                f'{prefix}_max': values[-1]}


class Diagnostics:
    """Publishes one DiagnosticStatus per node on /diagnostics once a second.

    ``provider`` returns (level 0..3, message, key/values) for the status.
    """

    def __init__(self, node: Node, provider: Callable[[], tuple[int, str, dict[str, Any]]],
                 period_s: float = 1.0) -> None:
        self.node = node
        self._provider = provider
        self._pub = node.create_publisher(type(diagnostics_msg(0, [])), '/diagnostics',
                                          topic_qos('/diagnostics'))
        self._timer = node.create_timer(period_s, self.publish)

    def publish(self) -> None:
        """Publish the status now."""
        level, text, values = self._provider()
        clean = {k: (f'{v:.6g}' if isinstance(v, float) and math.isfinite(v) else v)
                 for k, v in values.items()}
        clean.setdefault('scheduling', realtime.scheduling())
        self._pub.publish(diagnostics_msg(now_ns(self.node), [
            (self.node.get_fully_qualified_name(), level, text, clean)]))


class Deadline:
    """A watchdog timer: ``callback`` runs ``timeout_s`` after the last :meth:`restart`.

    From then on it runs every ``repeat_s`` until the next restart. No wake-up of its own
    while the stream it watches flows (a periodic check would delay the message it coincides
    with), and none before the first restart.
    """

    def __init__(self, node: Node, timeout_s: float, repeat_s: float,
                 callback: Callable[[], None]) -> None:
        self._timeout_ns = int(round(timeout_s * NS))
        self._repeat_ns = int(round(repeat_s * NS))
        self._callback = callback
        self._timer = node.create_timer(timeout_s, self._fire, autostart=False)

    def restart(self) -> None:
        """The watched stream is alive now: the deadline is ``timeout_s`` from here."""
        if self._timer.timer_period_ns != self._timeout_ns:
            self._timer.timer_period_ns = self._timeout_ns
        self._timer.reset()

    def cancel(self) -> None:
        """No more calls until the next :meth:`restart`."""
        self._timer.cancel()

    def _fire(self) -> None:
        if self._timer.timer_period_ns != self._repeat_ns:
            self._timer.timer_period_ns = self._repeat_ns
        self._callback()


class CdrInputs:
    """A node's subscriptions taken raw (CDR) and read by a :mod:`msg_adapters.cdr` decoder.

    Taking the serialized payload and unpacking it skips the rclpy message object, which costs
    10-70 us a message here (see msg_adapters/cdr.py). A payload the decoder refuses is never
    passed on: it is logged (the first of a topic, then every 100th) and counted per topic in
    :attr:`rejected`, for the node's diagnostics.
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.rejected: dict[str, int] = {}

    def subscribe(self, msg_type: Any, topic: str, decode: Callable[[bytes], Any],
                  callback: Callable[[Any], None], qos: QoSProfile) -> Any:
        """``callback(decode(payload))`` for every payload on ``topic`` that decodes."""
        def on_payload(data: bytes) -> None:
            value = self.decode(topic, decode, data)
            if value is not None:
                callback(value)
        return self.node.create_subscription(msg_type, topic, on_payload, qos, raw=True)

    def polled(self, msg_type: Any, topic: str, decode: Callable[[bytes], Any],
               qos: QoSProfile) -> 'PolledSubscription':
        """A :class:`PolledSubscription` whose :meth:`~PolledSubscription.take_all` decodes."""
        return PolledSubscription(self.node, msg_type, topic, qos,
                                  lambda data: self.decode(topic, decode, data))

    def decode(self, topic: str, decode: Callable[[bytes], Any], data: bytes) -> Any:
        """``decode(data)``, or None (logged, counted) if it is not a valid payload."""
        try:
            return decode(data)
        except AdapterError as exc:
            n = self.rejected.get(topic, 0) + 1
            self.rejected[topic] = n
            if n % 100 == 1:
                self.node.get_logger().warning(f'{topic}: malformed message rejected ({n} so '
                                               f'far): {exc}')
            return None

    @property
    def total_rejected(self) -> int:
        """Payloads rejected on all topics."""
        return sum(self.rejected.values())


class PolledSubscription:
    """A subscription that never wakes the node: it is read when the node wants it.

    For a stream a node only needs at the moment another message arrives (the estimator's gyro
    when the quad pose comes) or in a rare case (the controller's IMU attitude for its failsafe):
    each wake-up of a Python node for a message costs about 0.1 ms here, at the moment the
    control path is busiest. The middleware keeps the last ``depth`` messages (the topic's QoS)
    until :meth:`take_all`. Messages are taken raw and read by ``decode``, which returns None
    for one to drop.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile,
                 decode: Callable[[bytes], Any]) -> None:
        self._type = msg_type
        self._decode = decode
        self._sub = node.create_subscription(msg_type, topic, lambda _msg: None, qos,
                                             callback_group=NeverExecutes(), raw=True)

    def take_all(self) -> list[Any]:
        """The decoded messages that came since the last call, oldest first."""
        out = []
        with self._sub.handle:
            while True:
                taken = self._sub.handle.take_message(self._type, True)
                if taken is None:
                    return out
                value = self._decode(taken[0])
                if value is not None:
                    out.append(value)


def run(node_factory: Callable[[Sequence[str]], Node], argv: Sequence[str] | None = None, *,
        multithreaded: bool = False) -> int:
    """Entry point for a node (ros2/demos talker.py pattern).

    Spins until SIGINT/SIGTERM. ``node_factory`` is given the whole command line (its
    ``--ros-args`` name the parameter files: :func:`node_parameters`). A bad parameter set is
    reported in one line naming the files and the key and gives exit code 2. The node may
    define ``close()`` for work at shutdown; a ``trace`` attribute
    (:class:`fts_aerial.nodes.trace.StageTrace`) is written out at shutdown.
    """
    args = list(sys.argv if argv is None else argv)
    # before rclpy.init: the DDS threads it starts inherit the policy
    rt_message = realtime.apply_priority_from_env()
    # rclpy's own handlers turn SIGINT and SIGTERM into a shutdown of the context, which ends
    # spin() with ExternalShutdownException
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.ALL)
    node = None
    code = 0
    try:
        node = node_factory(args)
        if rt_message is not None:
            log = node.get_logger()
            (log.info if rt_message.startswith('real-time') else log.warning)(rt_message)
        # everything built so far lives as long as the node: out of the collector's way, so that
        # a full collection in flight walks only what the loop allocates (not the ~100 000
        # objects of rclpy, numpy and the messages' modules)
        gc.collect()
        gc.freeze()
        executor = MultiThreadedExecutor(num_threads=3) if multithreaded else \
            make_executor(logger=node.get_logger())
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamsError as exc:
        print(f'{args[0]}: {exc}', file=sys.stderr)
        code = 2
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        print(f'{args[0]}: {exc}', file=sys.stderr)  # a knob declared through rclpy
        code = 2
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            trace = getattr(node, 'trace', None)
            if trace is not None:
                trace.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
