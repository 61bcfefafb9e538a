"""A MAVLink link: one pymavlink connection, its signing and its receive thread.

The bridge node (``fts_aerial.nodes.mavlink_bridge``) and the emulated PX4 of the plant's
MAVLink mode (``fts_aerial.sim.px4_emulator``) both talk through a :class:`MavlinkLink`.

URLs as pymavlink spells them: ``udpin:HOST:PORT`` (bind and listen; replies go to every peer
heard so far, so nothing leaves before the first datagram arrives), ``udpout:HOST:PORT`` (send
first, from an ephemeral port), ``udp:HOST:PORT`` (same as ``udpin``), ``tcp:HOST:PORT``
(connect), ``tcpin:HOST:PORT`` (accept), or a serial device (``/dev/ttyACM0``, ``COM3``) at
``baud``.

Signing (MAVLink 2): a 32-byte secret key; every outgoing message is signed. Incoming ones that
are unsigned, wrongly signed or replayed (an old timestamp) are dropped by pymavlink and counted
(:meth:`MavlinkLink.signing_counters`), unless ``accept_unsigned``: then pymavlink still takes
them (it tells an unsigned message from a badly signed one only in its counters).

Life cycle: the constructor checks the URL and opens nothing. :meth:`MavlinkLink.open` reads the
key file, opens the connection and starts the receive thread, which hands every decoded message
to ``on_message`` (on that thread); :meth:`MavlinkLink.close`, or leaving a ``with`` block,
stops the thread and closes the connection. A URL, a key file or a socket that fails is a
:class:`~fts_aerial.core.params.ParamsError` naming the parameter and why.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault('MAVLINK20', '1')  # MAVLink 2 (signing); before pymavlink is imported

from fts_aerial.core.params import ParamsError  # noqa: E402

__all__ = ['MavlinkLink', 'check_url', 'load_signing_key', 'open_connection']

_NETWORK_SCHEMES = ('udpin', 'udpout', 'udp', 'tcp', 'tcpin')
#: how long the receive thread blocks for one message before it looks at the stop flag [s]
RECEIVE_POLL_S = 0.1


def check_url(url: str, *, source: str = 'url', key: str = 'url') -> str:
    """``url`` if it is a MAVLink URL this module can open, else a ParamsError naming it."""
    usage = 'udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device'
    if not isinstance(url, str) or not url:
        raise ParamsError(source, key, f'{url!r} is not a MAVLink URL ({usage})')
    if url.startswith('/dev/') or url.upper().startswith('COM'):
        return url
    scheme, _, address = url.partition(':')
    host, _, port = address.rpartition(':')
    if scheme not in _NETWORK_SCHEMES:
        raise ParamsError(source, key, f'{url!r} is not a MAVLink URL ({usage})')
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ParamsError(source, key, f'{url!r}: needs {scheme}:HOST:PORT with a port in '
                          '1..65535')
    return url


def load_signing_key(path: str | Path, *, source: str | None = None,
                     key: str = 'signing_key_file') -> bytes:
    """A 32-byte MAVLink 2 signing key from a file (raw bytes or 64 hex digits)."""
    path = Path(path)
    source = str(path) if source is None else source
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ParamsError(source, key, f'cannot read {str(path)!r}: {exc.strerror}') from exc
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode())
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == 32:
        return data
    raise ParamsError(source, key, f'{str(path)!r} needs 32 raw bytes or 64 hexadecimal digits')


def open_connection(url: str, *, system_id: int, component_id: int, baud: int = 57600,
                    source: str = 'url', key: str = 'url') -> Any:
    """A pymavlink connection for ``url``, open; a bad or unusable URL is a ParamsError."""
    from pymavlink import mavutil
    check_url(url, source=source, key=key)
    try:
        return mavutil.mavlink_connection(url, baud=baud, source_system=system_id,
                                          source_component=component_id, autoreconnect=True)
    except Exception as exc:  # noqa: BLE001 -- pymavlink raises OSError, ValueError, ...
        raise ParamsError(source, key, f'cannot open {url!r}: {exc}') from exc


class MavlinkLink:
    """One MAVLink endpoint: sends under a lock, receives on its own thread.

    Args:
        url: where to connect (see the module docstring); checked here, opened by :meth:`open`.
        system_id, component_id: our ids in every message we send.
        on_message: called on the receive thread with every decoded message (``BAD_DATA`` is
            skipped); what it raises goes to ``on_error`` and the thread carries on.
        on_error: called with what the connection or ``on_message`` raised (default: ignored).
        baud: serial baud rate (ignored on the network).
        signing_key_file: the key (see :func:`load_signing_key`); None: no signing.
        accept_unsigned: with signing, whether incoming messages that fail the signature check
            (unsigned ones included) are still taken.
        source, url_key, key_file_key: how errors name the parameters (file or node, keys).
        name: the receive thread's name.
        clock_ns: the clock its ``time_boot_ms`` counts on [ns] (default: the monotonic
            clock; a node passes its own, which follows simulated time with ``use_sim_time``).

    It counts the messages it has sent to a peer and the ones it has handed to
    ``on_message`` (once that returned), per sender (:meth:`lockstep_counters`: the channels
    of a lockstep report).
    """

    def __init__(self, url: str, *, system_id: int, component_id: int,
                 on_message: Callable[[Any], None],
                 on_error: Callable[[Exception], None] | None = None, baud: int = 57600,
                 signing_key_file: str | Path | None = None, accept_unsigned: bool = True,
                 source: str = 'url', url_key: str = 'url',
                 key_file_key: str = 'signing_key_file', name: str = 'mavlink-rx',
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.url = check_url(url, source=source, key=url_key)
        self.system_id = system_id
        self.component_id = component_id
        self.baud = baud
        self.signing_key_file = None if signing_key_file is None else Path(signing_key_file)
        self.accept_unsigned = accept_unsigned
        self.name = name
        self.send_errors = 0
        self._on_message = on_message
        self._on_error = on_error
        self._source, self._url_key, self._key_file_key = source, url_key, key_file_key
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._clock_ns = clock_ns
        self._boot_ns = clock_ns()
        self._sent = 0  # messages written to a peer
        self._received: dict[str, int] = {}  # per sender 'SYS/COMP': handed to on_message
        self._count_lock = threading.Lock()

    @property
    def signing(self) -> bool:
        """Whether messages are signed (a key file was given)."""
        return self.signing_key_file is not None

    @property
    def is_open(self) -> bool:
        """Between :meth:`open` and :meth:`close`."""
        return self._conn is not None

    def open(self) -> MavlinkLink:
        """Read the key, open the connection, start receiving; returns the link."""
        if self._conn is not None:
            raise RuntimeError(f'MAVLink link {self.url!r} is already open')
        key = None if self.signing_key_file is None else load_signing_key(
            self.signing_key_file, source=self._source, key=self._key_file_key)
        conn = open_connection(self.url, system_id=self.system_id,
                               component_id=self.component_id, baud=self.baud,
                               source=self._source, key=self._url_key)
        if key is not None:
            # pymavlink asks this for every message whose signature is missing or wrong (and
            # without a callback refuses them all uncounted)
            accept = bool(self.accept_unsigned)
            conn.setup_signing(key, sign_outgoing=True,
                               allow_unsigned_callback=lambda _mav, _msg_id: accept)
        # a udpin connection adds every new peer to the set its write() iterates: reads and
        # writes take turns (a read never blocks: pymavlink waits in select(), outside it)
        read = conn.recv

        def locked_read(n: int | None = None) -> Any:
            with self._lock:
                return read(n)
        conn.recv = locked_read
        self._boot_ns = self._clock_ns()
        self._stop.clear()
        self._conn = conn
        self._thread = threading.Thread(target=self._receive, args=(conn,), name=self.name,
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the receive thread and close the connection (again: nothing)."""
        conn, thread = self._conn, self._thread
        if conn is None:
            return
        self._stop.set()
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0 + RECEIVE_POLL_S)
        with self._lock:
            self._conn = None
            self._thread = None
            conn.close()

    def __enter__(self) -> MavlinkLink:
        return self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def send(self, write: Callable[[Any], None]) -> bool:
        """Call ``write(mav)`` on pymavlink's MAVLink object (``lambda m: m.ping_send(..)``).

        False when the connection refused it (an OSError, counted in ``send_errors``). A udpin
        link that has heard nobody yet sends nothing and still returns True (the message is
        not counted as sent).
        """
        with self._lock:
            conn = self._conn
            if conn is None:
                raise RuntimeError(f'MAVLink link {self.url!r} is not open')
            try:
                write(conn.mav)
            except OSError:
                self.send_errors += 1
                return False
            if not (getattr(conn, 'udp_server', False) and not conn.clients):
                with self._count_lock:
                    self._sent += 1
        return True

    def time_boot_ms(self) -> int:
        """Milliseconds since :meth:`open`, as MAVLink's uint32 ``time_boot_ms`` (wraps)."""
        return ((self._clock_ns() - self._boot_ns) // 1_000_000) & 0xFFFFFFFF

    def lockstep_counters(self) -> tuple[dict[str, int], dict[str, int]]:
        """(taken, sent) per channel ``mavlink:SYS/COMP`` (the sender's ids), as counted."""
        with self._count_lock:
            rx = {f'mavlink:{k}': n for k, n in self._received.items()}
            tx = {f'mavlink:{self.system_id}/{self.component_id}': self._sent}
        return rx, tx

    #: called on the receive thread after each message is counted (a lockstep report)
    on_received: Callable[[], None] | None = None

    def signing_counters(self) -> dict[str, int]:
        """Incoming messages pymavlink dropped: unsigned (refused) and with a bad signature."""
        conn = self._conn
        if conn is None:
            return {'rejected_unsigned': 0, 'bad_signatures': 0}
        sig = conn.mav.signing
        return {'rejected_unsigned': int(sig.reject_count),
                'bad_signatures': int(sig.badsig_count)}

    def _receive(self, conn: Any) -> None:
        while not self._stop.is_set():
            try:
                msg = conn.recv_match(blocking=True, timeout=RECEIVE_POLL_S)
                if msg is None or msg.get_type() == 'BAD_DATA':
                    continue
                try:
                    self._on_message(msg)
                finally:
                    sender = f'{msg.get_srcSystem()}/{msg.get_srcComponent()}'
                    with self._count_lock:
                        self._received[sender] = self._received.get(sender, 0) + 1
                    if self.on_received is not None:
                        self.on_received()
            except Exception as exc:  # noqa: BLE001 -- a broken link or message must not end it
                if self._stop.is_set():
                    return
                if self._on_error is not None:
                    self._on_error(exc)
                self._stop.wait(RECEIVE_POLL_S)  # a link that fails at once must not spin
