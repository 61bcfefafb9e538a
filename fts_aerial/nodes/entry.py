"""A node's entry point: construct from the command line, open, spin, shut down cleanly."""

from __future__ import annotations

import gc
import sys
from typing import Any, Callable, Sequence

import rclpy
import rclpy.signals
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from fts_aerial import realtime
from fts_aerial.core.params import ParamsError
from fts_aerial.nodes.executor import make_executor

__all__ = ['opened', 'run']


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
        _lockstep(node, executor)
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
            code = code or int(getattr(node, 'exit_code', 0))
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _lockstep(node: Node, executor: Any) -> None:
    """A node of the control path on simulated time answers in lockstep (its reports).

    The node's class says it is one (``LOCKSTEP = True``); its executor must be the lean one,
    which reports the node idle (:mod:`fts_aerial.nodes.lockstep`). ``on_lockstep(reporter)``
    lets the node count channels of its own (a MAVLink link).
    """
    from fts_aerial.nodes.executor import LeanExecutor
    from fts_aerial.nodes.lockstep import LockstepReporter, sim_time
    if not getattr(node, 'LOCKSTEP', False) or not sim_time(node):
        return
    if not isinstance(executor, LeanExecutor):
        raise ParamsError(f'node {node.get_fully_qualified_name()}', 'use_sim_time',
                          'lockstep needs the lean executor (FTS_EXECUTOR=lean), which '
                          'reports the node idle; this rclpy fell back to another')
    reporter = LockstepReporter(node)
    executor.lockstep = reporter
    hook = getattr(node, 'on_lockstep', None)
    if hook is not None:
        hook(reporter)
