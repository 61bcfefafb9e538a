"""Real-time scheduling for the control path (SCHED_FIFO).

What a ground station that flies does (and what ``fts-bringup --realtime`` does for the nodes it
starts):

- the nodes on the path mocap -> state -> command (plant, estimator, controller, MAVLink
  bridge) run under ``SCHED_FIFO``, so that the recorder, the status line or anything else on the
  machine cannot delay a frame; the priority comes from the environment variable
  ``FTS_RT_PRIORITY`` (1-98), read by every node before rclpy starts its threads, so the DDS
  threads run at the same priority. On a real install: ``FTS_RT_PRIORITY=50 ros2 run fts_aerial
  controller`` (it needs root or CAP_SYS_NICE, or an ``rtprio`` limit in
  /etc/security/limits.conf);
- no CPU wake-up latency request (``/dev/cpu_dma_latency``): on bare metal it is the usual
  companion of SCHED_FIFO, but in a virtual machine it keeps the idle virtual cores polling, and
  here that made the host throttle the whole machine for about 100 ms at a time. Set it
  outside fts_aerial (e.g. ``tuned-adm profile latency-performance``) where it helps.

Transport: between the nodes on one machine Fast DDS uses its shared-memory transport, under
real time as without. ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` would be the way to make it use UDP,
but with the Jazzy PyPI wheels (Fast DDS 2.14.5, rmw_fastrtps 8.4.3) under
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` it has no effect: every node still maps its
shared-memory ports and the data sends no datagram (``bench/bench_floor.py`` prints which
transport a hop used). The figures in the README are all measured over shared memory.

Linux's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) leaves
the rest of the machine some time even if a real-time process were to spin.
"""

from __future__ import annotations

import os
from typing import Optional

__all__ = ['ENV_PRIORITY', 'apply_priority_from_env', 'scheduling']

ENV_PRIORITY = 'FTS_RT_PRIORITY'


def apply_priority_from_env() -> Optional[str]:
    """Switch this process to SCHED_FIFO at ``$FTS_RT_PRIORITY``; a message saying what happened.

    None when the variable is not set. Threads created afterwards inherit the policy. Never
    raises: a bad value or a refused switch is reported in the message and the process runs on
    under the normal scheduler.
    """
    raw = os.environ.get(ENV_PRIORITY, '').strip()
    if not raw or raw == '0':
        return None
    try:
        priority = int(raw)
    except ValueError:
        return f'{ENV_PRIORITY}={raw!r} is not an integer: normal scheduling'
    if not 1 <= priority <= 98:
        return f'{ENV_PRIORITY}={priority} is outside 1..98: normal scheduling'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return (f'SCHED_FIFO {priority} refused ({exc.strerror or exc}): normal scheduling; '
                'it needs root, CAP_SYS_NICE or an rtprio limit')
    return f'real-time scheduling: SCHED_FIFO priority {priority}'


def scheduling() -> str:
    """This process's policy, e.g. 'SCHED_FIFO 50' or 'SCHED_OTHER'."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: 'SCHED_OTHER', os.SCHED_FIFO: 'SCHED_FIFO',
             os.SCHED_RR: 'SCHED_RR', getattr(os, 'SCHED_BATCH', -1): 'SCHED_BATCH',
             getattr(os, 'SCHED_IDLE', -2): 'SCHED_IDLE'}
    name = names.get(policy, str(policy))
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        return f'{name} {os.sched_getparam(0).sched_priority}'
    return name
