"""A Modbus TCP server that behaves like a LabJack T-series' analog inputs.

Real Modbus TCP on a loopback socket (threads + plain sockets, written independently of
``vbi_ros.devices.labjack_modbus`` so the client under test is checked against a second
implementation): AIN *n* is served as a big-endian float32 in input registers ``2n``
(high word) and ``2n + 1`` (also readable with 0x03, as on the device). Values come from
ground-truth callables ``volts(t)`` per AIN, ``t`` in seconds since ``start()``; AINs without
a callable read 0 V; registers beyond ``n_ain`` answer exception 0x02, other function codes
exception 0x01, a bad quantity exception 0x03.

Fault knobs (attributes, changeable while running):

* ``noise_v``: standard deviation of Gaussian noise added to every served value;
* ``corrupt_probability`` + ``corrupt_modes``: a response is garbled with one of
  ``truncate`` (only a prefix is sent), ``drop_byte`` (one byte removed), ``bad_header``
  (one bit of the MBAP header / function / byte count flipped) or ``garbage_prefix``
  (random bytes before an intact frame: decodable);
* ``disconnect_clients()``: close every open connection now;
* ``refuse_connections``: accept, then close immediately (the device "is gone");
* ``stall(duration_s)`` / ``stall_s``: hold responses (sent late, not lost).

Every answered read is recorded (``served()``) with the ground truth, the value actually
served and the fault applied, for tests.
"""
from __future__ import annotations

import dataclasses
import random
import socket
import struct
import threading
import time
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple

CORRUPT_MODES = ("truncate", "drop_byte", "bad_header", "garbage_prefix")
#: modes after which the client cannot recover that response
DESTRUCTIVE_MODES = ("truncate", "drop_byte", "bad_header")


@dataclasses.dataclass(frozen=True)
class ServedRead:
    t: float                       # ground-truth time, s since start()
    transaction_id: int
    function: int
    address: int
    count: int
    ains: Tuple[int, ...]          # AINs fully covered by the read
    truth: Tuple[float, ...]       # volts(t) per AIN (float64)
    served: Tuple[float, ...]      # value actually put in the registers (float32, with noise)
    fault: Optional[str]           # corrupt mode applied, or None


class LabJackModbusServer:
    def __init__(self, channels: Mapping[int, Callable[[float], float]], *,
                 host: str = "127.0.0.1", port: int = 0, n_ain: int = 14, seed: int = 0,
                 noise_v: float = 0.0, corrupt_probability: float = 0.0,
                 corrupt_modes: Sequence[str] = CORRUPT_MODES, stall_s: float = 0.0) -> None:
        for ain in channels:
            if not 0 <= ain < n_ain:
                raise ValueError(f"AIN{ain} is outside 0...{n_ain - 1}")
        bad = set(corrupt_modes) - set(CORRUPT_MODES)
        if bad:
            raise ValueError(f"unknown corrupt modes {sorted(bad)}")
        self.channels: Dict[int, Callable[[float], float]] = dict(channels)
        self.n_ain = int(n_ain)
        self._bind = (host, int(port))
        self.host, self.port = host, int(port)
        self.noise_v = float(noise_v)
        self.corrupt_probability = float(corrupt_probability)
        self.corrupt_modes = tuple(corrupt_modes)
        self.stall_s = float(stall_s)
        self.refuse_connections = False
        self._stall_until = 0.0
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._served: List[ServedRead] = []
        self._conns: List[socket.socket] = []
        self._threads: List[threading.Thread] = []
        self._stop = threading.Event()
        self._listener: Optional[socket.socket] = None
        self._t0 = 0.0
        self.connections_accepted = 0
        self.connections_refused = 0
        self.requests_bad = 0

    # ---------------------------------------------------------------------- lifecycle
    def start(self) -> "LabJackModbusServer":
        if self._listener is not None:
            return self
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind(self._bind)
        ls.listen(8)
        ls.settimeout(0.05)
        self._listener = ls
        self.host, self.port = ls.getsockname()[:2]
        self._stop.clear()
        self._t0 = time.monotonic()
        t = threading.Thread(target=self._accept_loop, name="labjack-emu-accept", daemon=True)
        self._threads.append(t)
        t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.disconnect_clients()
        while self._threads:               # the accept thread may still add one
            self._threads.pop().join(timeout=2.0)
        self.disconnect_clients()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def __enter__(self) -> "LabJackModbusServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------------ faults
    def disconnect_clients(self) -> int:
        """Close every open client connection; return how many were closed."""
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        return len(conns)

    def stall(self, duration_s: float) -> None:
        """Hold every response until ``duration_s`` from now."""
        self._stall_until = time.monotonic() + duration_s

    def served(self) -> List[ServedRead]:
        with self._lock:
            return list(self._served)

    @property
    def n_open_connections(self) -> int:
        with self._lock:
            return len(self._conns)

    def now(self) -> float:
        return time.monotonic() - self._t0

    # ---------------------------------------------------------------------- internals
    def _accept_loop(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            if self.refuse_connections:
                self.connections_refused += 1
                conn.close()
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(0.05)
            with self._lock:
                self._conns.append(conn)
            self.connections_accepted += 1
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True,
                                 name="labjack-emu-conn")
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket) -> None:
        buf = b""
        try:
            while not self._stop.is_set():
                try:
                    data = conn.recv(4096)
                except socket.timeout:
                    continue
                except OSError:
                    return
                if not data:
                    return
                buf += data
                while len(buf) >= 7:
                    tid, proto, length = struct.unpack(">HHH", buf[:6])
                    if proto != 0 or not 2 <= length <= 254:
                        self.requests_bad += 1
                        return                       # a device drops a broken stream
                    if len(buf) < 6 + length:
                        break
                    unit, pdu = buf[6], buf[7:6 + length]
                    buf = buf[6 + length:]
                    reply = self._answer(tid, unit, pdu)
                    if reply and not self._send(conn, reply):
                        return
        finally:
            with self._lock:
                if conn in self._conns:
                    self._conns.remove(conn)
            conn.close()

    def _send(self, conn: socket.socket, reply: bytes) -> bool:
        deadline = max(self._stall_until, time.monotonic()) + self.stall_s
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._stop.wait(min(remaining, 0.05))
        try:
            conn.sendall(reply)
            return True
        except OSError:
            return False

    def _answer(self, tid: int, unit: int, pdu: bytes) -> bytes:
        def exception(code: int) -> bytes:
            return struct.pack(">HHHBBB", tid, 0, 3, unit, (pdu[0] | 0x80) & 0xFF, code)

        fc = pdu[0]
        if fc not in (0x03, 0x04):
            return exception(0x01)
        if len(pdu) != 5:
            return exception(0x03)
        address, count = struct.unpack(">HH", pdu[1:5])
        if not 1 <= count <= 125:
            return exception(0x03)
        if address + count > 2 * self.n_ain:
            return exception(0x02)
        t = self.now()
        first_ain, last_ain = address // 2, (address + count - 1) // 2
        ains = tuple(range(first_ain, last_ain + 1))
        truth, served = [], []
        with self._lock:
            noise = [self._rng.gauss(0.0, self.noise_v) if self.noise_v else 0.0 for _ in ains]
        for ain, n in zip(ains, noise):
            fn = self.channels.get(ain)
            v = float(fn(t)) if fn is not None else 0.0
            truth.append(v)
            served.append(struct.unpack(">f", struct.pack(">f", v + n))[0])
        words = b"".join(struct.pack(">f", v) for v in served)
        regs = words[2 * address - 4 * first_ain:][:2 * count]
        reply = struct.pack(">HHHBBB", tid, 0, 3 + 2 * count, unit, fc, 2 * count) + regs
        fault = None
        with self._lock:
            if self.corrupt_modes and self._rng.random() < self.corrupt_probability:
                fault = self._rng.choice(self.corrupt_modes)
                reply = self._corrupt(reply, fault)
            covered = tuple(a for a in ains if 2 * a >= address and 2 * a + 1 < address + count)
            self._served.append(ServedRead(
                t, tid, fc, address, count, covered,
                tuple(v for a, v in zip(ains, truth) if a in covered),
                tuple(v for a, v in zip(ains, served) if a in covered), fault))
        return reply

    def _corrupt(self, reply: bytes, mode: str) -> bytes:
        rng = self._rng
        if mode == "truncate":
            return reply[:rng.randrange(1, len(reply))]
        if mode == "drop_byte":
            i = rng.randrange(len(reply))
            return reply[:i] + reply[i + 1:]
        if mode == "bad_header":
            b = bytearray(reply)
            bit = rng.randrange(9 * 8)
            b[bit // 8] ^= 1 << (bit % 8)
            return bytes(b)
        garbage = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 24)))
        return garbage + reply
