"""What every acquisition driver node shares: lifecycle, source threads, block assembly,
time stamps, reconnects with backoff, diagnostics, QoS, clean shutdown.

No physics and no device protocol here: a driver gets :class:`SampleSource` objects from
``source_factory`` and turns their blocks into messages. The pure parts (:class:`Backoff`,
:class:`BlockAssembler`, :class:`NoiseMeter`, :class:`SourceWorker`) do not touch rclpy.

Threads
-------
* one :class:`SourceWorker` per source: opens it (again, after a loss, with exponential
  backoff), reads it every ``poll_period`` and pushes its samples into the assembler;
* one assembler thread: cuts the merged stream into blocks of ``block_length`` samples and
  publishes them (only while the lifecycle state is *active*);
* the executor thread: lifecycle services, the diagnostics timer.

Time and sample indices
-----------------------
The driver has one sample index ``j`` for all its channels, and::

    stamp(sample j) = t_open + j / sample_rate           (node clock)

``t_open`` is the node clock's reading at the first sample of the first source placed on the
time axis (``j = 0``). A message's ``header.stamp`` is the stamp of its first sample,
``first_sample_index`` its ``j``, ``sample_period`` 1 / rate. Blocks start at multiples of
``block_length``, so consecutive messages tile the index axis without overlap.

Placing a source on the time axis (*anchoring*), after every (re)open: during the first
``anchor_window`` seconds of its data the worker records, for each read, ``t_arrival -
(k_last) / rate`` (host monotonic clock), an upper bound of the time of the source's own
index 0 because a sample cannot arrive before it was taken. The minimum over the window is the
estimate (the minimum-latency read wins); the source's offset is ``offset = round((t0 -
t_open) * rate)``, so source sample ``k`` is driver sample ``j = k + offset``. The error is
the smallest arrival latency in the window (on the pty emulator below 1-3 ms; on a USB-serial
adapter its latency timer, 1-16 ms: set it to low latency). The sensors are not hardware
synchronised; this aligns them to within that latency.

Drift: the sensors' clocks are not the host's. Every 2 s the worker computes the minimum of
``t_arrival - stamp(j_last)`` over the window (its *clock error*, reported on /diagnostics in
ms); when ``|clock error| > resync_threshold`` the source is re-placed by ``round(error *
rate)`` samples (a *resync*, counted): a slow sensor leaves DROPOUT samples, a fast one has
samples dropped as late. The stamps therefore follow the host clock to within
``resync_threshold`` + the arrival latency; within a block the spacing is the nominal period.
With ``use_sim_time`` the anchor ``t_open`` is taken from the sim clock (at configure, or at
the first block after ``/clock`` started if it still read 0); the spacing stays the device's
real-time period, so sim time should run at real-time speed for stamps to match.

Merging several sources (one serial sensor per channel): all run at the same nominal rate
(checked at configure); samples are aligned by driver index ``j``. A block is published as
soon as every channel has data up to its end, or ``max_latency`` seconds after its last sample
was due, whichever is first; samples that have not arrived then are NaN with status DROPOUT
(a missing or late sensor never holds the others back), and samples that arrive for an
already published block are dropped and counted as *late*.

Reconnects: a source whose ``read()`` raises :class:`SourceError` is closed and reopened by its
worker after ``reconnect_backoff_min`` seconds, doubling up to ``reconnect_backoff_max`` (with
+-10 % jitter), until it works; the node stays in its lifecycle state, keeps publishing (with
DROPOUT for the lost channel) and reports the loss on /diagnostics (ERROR while disconnected).
"""
from __future__ import annotations

import dataclasses
import math
import random
import threading
import time
import traceback
from collections import deque
from typing import Any, Callable, Deque, Dict, List, Optional, Sequence, Tuple

import numpy as np

from vbi_ros.devices.source import SampleBlock, SourceError, SourceStats, Status
from vbi_ros.nodes.source_factory import (DriverConfig, ParameterError, SourceBinding,
                                          build_driver_config, parameter_specs)

DROPOUT = int(Status.DROPOUT)
DRIFT_WINDOW_S = 2.0


# =============================================================================== pure parts

class Backoff:
    """Exponential backoff: min_s, 2 min_s, 4 min_s, ... capped at max_s, +-jitter."""

    def __init__(self, min_s: float, max_s: float, factor: float = 2.0,
                 jitter: float = 0.1, seed: Optional[int] = None) -> None:
        if not (0 < min_s <= max_s) or factor < 1:
            raise ValueError("Backoff: need 0 < min_s <= max_s and factor >= 1")
        self.min_s, self.max_s, self.factor, self.jitter = min_s, max_s, factor, jitter
        self.attempts = 0
        self._rng = random.Random(seed)

    def next(self) -> float:
        base = min(self.max_s, self.min_s * self.factor ** self.attempts)
        self.attempts += 1
        return base * (1.0 + self.jitter * (2.0 * self._rng.random() - 1.0))

    def reset(self) -> None:
        self.attempts = 0


@dataclasses.dataclass
class AssembledBlock:
    """One output block: driver indices ``first_index ... first_index + n - 1``."""

    first_index: int
    values: np.ndarray            # (n, n_channels), NaN where status != OK
    status: np.ndarray            # (n, n_channels) uint8
    missing: np.ndarray           # (n_channels,) samples that had not arrived (DROPOUT)
    complete: bool                # every channel had arrived (not published by deadline)


class BlockAssembler:
    """Merges the channels of several sources by driver index and cuts fixed-length blocks.

    Thread-safe. ``t_open`` (host monotonic time of index 0) is set once by the first anchored
    source (:meth:`set_origin`). Nothing is emitted before :meth:`start`; pushes before it are
    ignored. A ring buffer of ``buffer_s`` seconds holds pending samples.

    Deadline and stalls: a block that is not complete is published once its deadline
    (``max_latency`` after its last sample was due) has passed *and* every channel still
    missing data was read after that deadline (:meth:`mark_read`) or is not streaming
    (disconnected, being placed on the time axis). So a stall of the driver process itself
    (all threads late) does not turn data waiting in the OS buffers into DROPOUT; only a
    source that had its chance and still has nothing is. ``hard_timeout`` after the deadline
    the block goes out regardless (a read stuck inside the device library).
    """

    def __init__(self, n_channels: int, sample_rate: float, block_length: int,
                 max_latency: float, buffer_s: float = 10.0,
                 hard_timeout: float = 2.0) -> None:
        self.n_channels = int(n_channels)
        self.rate = float(sample_rate)
        self.N = int(block_length)
        self.max_latency = float(max_latency)
        n_blocks = max(4, int(math.ceil(buffer_s * self.rate / self.N)))
        self.B = n_blocks * self.N
        self._values = np.full((self.B, self.n_channels), np.nan)
        self._status = np.full((self.B, self.n_channels), DROPOUT, dtype=np.uint8)
        self._filled = np.zeros((self.B, self.n_channels), dtype=bool)
        self._high = np.full(self.n_channels, -1, dtype=np.int64)   # max j written + 1
        self.cond = threading.Condition()
        self.t_open: Optional[float] = None
        self.next_j0: Optional[int] = None
        self.hard_timeout = float(hard_timeout)
        self.late = np.zeros(self.n_channels, dtype=np.int64)
        self.overflow = np.zeros(self.n_channels, dtype=np.int64)
        self.start_j0: Optional[int] = None
        # last time each channel's source finished a read; whether it is streaming
        self._read_done = np.full(self.n_channels, -math.inf)
        self._streaming = np.zeros(self.n_channels, dtype=bool)

    # -- time axis
    def set_origin(self, t0: float) -> float:
        """Set t_open if not set yet; return it."""
        with self.cond:
            if self.t_open is None:
                self.t_open = float(t0)
            return self.t_open

    def time_of(self, j: float) -> float:
        assert self.t_open is not None
        return self.t_open + j / self.rate

    def index_at(self, t: float) -> float:
        assert self.t_open is not None
        return (t - self.t_open) * self.rate

    def start(self, now: float) -> int:
        """Begin emitting at the first block boundary at or after the index of ``now``."""
        with self.cond:
            assert self.t_open is not None, "start() before any source was anchored"
            j = max(0, int(math.ceil(self.index_at(now) - 1e-9)))
            self.next_j0 = -(-j // self.N) * self.N
            self.start_j0 = self.next_j0
            self.cond.notify_all()
            return self.next_j0

    def mark_read(self, columns: Sequence[int], t_done: float, streaming: bool) -> None:
        """A source finished a read at ``t_done`` (its samples already pushed)."""
        with self.cond:
            for ch in columns:
                if ch >= 0:
                    self._read_done[ch] = t_done
                    self._streaming[ch] = streaming
            self.cond.notify_all()

    # -- input
    def push(self, columns: Sequence[int], first_index: int, values: np.ndarray,
             status: np.ndarray) -> int:
        """Samples ``first_index ...`` of source columns mapped to ``columns`` (driver channel
        per source column, -1 = unused). Returns how many samples were late."""
        values = np.asarray(values, dtype=float)
        status = np.asarray(status, dtype=np.uint8)
        n = values.shape[0]
        if n == 0:
            return 0
        with self.cond:
            if self.next_j0 is None:
                return 0
            lo = self.next_j0
            hi = lo + self.B
            j = first_index + np.arange(n, dtype=np.int64)
            late_mask = j < lo
            over_mask = j >= hi
            ok = ~(late_mask | over_mask)
            # before the start index: not late, just before the stream began
            n_late = int((late_mask & (j >= (self.start_j0 or 0))).sum())
            for src_col, ch in enumerate(columns):
                if ch < 0:
                    continue
                self.late[ch] += n_late
                self.overflow[ch] += int(over_mask.sum())
                if not ok.any():
                    continue
                rows = j[ok] % self.B
                self._values[rows, ch] = values[ok, src_col]
                self._status[rows, ch] = status[ok, src_col]
                self._filled[rows, ch] = True
                self._high[ch] = max(self._high[ch], int(j[ok][-1]) + 1)
            self.cond.notify_all()
            return n_late

    # -- output
    def next_deadline(self) -> Optional[float]:
        """Host time at which the next block is due (None before start)."""
        with self.cond:
            if self.next_j0 is None or self.t_open is None:
                return None
            return self.time_of(self.next_j0 + self.N) + self.max_latency

    def pop_ready(self, now: float) -> List[AssembledBlock]:
        out: List[AssembledBlock] = []
        with self.cond:
            while self.next_j0 is not None and self.t_open is not None:
                j0 = self.next_j0
                j_end = j0 + self.N
                have = self._high >= j_end
                complete = bool(np.all(have))
                deadline = self.time_of(j_end) + self.max_latency
                due = now >= deadline and bool(np.all(
                    have | ~self._streaming | (self._read_done >= deadline)))
                if not (complete or due or now >= deadline + self.hard_timeout):
                    break
                r0 = j0 % self.B
                rows = slice(r0, r0 + self.N)
                filled = self._filled[rows].copy()
                values = np.where(filled, self._values[rows], np.nan)
                status = np.where(filled, self._status[rows], DROPOUT).astype(np.uint8)
                values[status != int(Status.OK)] = np.nan
                self._filled[rows] = False
                self.next_j0 = j_end
                out.append(AssembledBlock(j0, values, status, (~filled).sum(axis=0),
                                          complete))
        return out


class NoiseMeter:
    """Robust noise estimate per channel from second differences of consecutive OK samples:
    ``std ~= 1.4826 * median(|x[k+1] - 2 x[k] + x[k-1]|) / sqrt(6)`` (white noise; a smooth
    signal adds ``x''(t) / rate^2``, negligible when the plate is at rest)."""

    def __init__(self, n_channels: int, max_keep: int = 20000) -> None:
        self._d: List[Deque[float]] = [deque(maxlen=max_keep) for _ in range(n_channels)]
        self._tail: List[np.ndarray] = [np.zeros(0) for _ in range(n_channels)]
        self._lock = threading.Lock()

    def add(self, values: np.ndarray) -> None:
        with self._lock:
            self._add(values)

    def _add(self, values: np.ndarray) -> None:
        for c in range(values.shape[1]):
            x = np.concatenate([self._tail[c], values[:, c]])
            self._tail[c] = x[-2:]
            if x.size >= 3:
                d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
                d2 = d2[np.isfinite(d2)]
                self._d[c].extend(np.abs(d2).tolist())

    def take(self) -> List[Optional[float]]:
        """The estimate per channel since the last call (None: fewer than 10 values)."""
        with self._lock:
            data = [np.fromiter(d, float) for d in self._d]
            for d in self._d:
                d.clear()
        return [1.4826 * float(np.median(x)) / math.sqrt(6.0) if x.size >= 10 else None
                for x in data]


class _Counters:
    """Totals of SourceStats counters across reopens of sources that reset them at open()."""

    FIELDS = ("samples", "frames_ok", "bytes_dropped", "frames_corrupt", "samples_lost",
              "reconnects")

    def __init__(self) -> None:
        self._last = {f: 0 for f in self.FIELDS}
        self._base = {f: 0 for f in self.FIELDS}
        self._status_last: Dict[int, int] = {}
        self._status_base: Dict[int, int] = {}

    def update(self, st: SourceStats) -> Dict[str, int]:
        out = {}
        for f in self.FIELDS:
            v = int(getattr(st, f))
            if v < self._last[f]:
                self._base[f] += self._last[f]
            self._last[f] = v
            out[f] = self._base[f] + v
        return out

    def status_totals(self, st: SourceStats) -> Dict[int, int]:
        counts = dict(st.status_counts)
        if sum(counts.values()) < sum(self._status_last.values()):
            for k, v in self._status_last.items():
                self._status_base[k] = self._status_base.get(k, 0) + v
        self._status_last = counts
        keys = set(counts) | set(self._status_base)
        return {k: counts.get(k, 0) + self._status_base.get(k, 0) for k in sorted(keys)}


class SourceWorker:
    """Reads one source in a thread, reconnects it with backoff, pushes to the assembler."""

    def __init__(self, binding: SourceBinding, assembler: BlockAssembler, cfg: DriverConfig,
                 log: Callable[[str, str], None]) -> None:
        self.binding = binding
        self.source = binding.source
        self.assembler = assembler
        self.cfg = cfg
        self.rate = float(binding.source.sample_rate)    # == cfg.sample_rate (checked)
        self._log = log
        self.backoff = Backoff(cfg.reconnect_backoff_min, cfg.reconnect_backoff_max)
        self.max_read = max(cfg.block_length, int(math.ceil(0.25 * self.rate)))
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.lock = threading.Lock()
        # state (read by the diagnostics under self.lock)
        self.is_open = False
        self.state = "closed"            # closed | anchoring | streaming | backoff
        self.last_error = ""
        self.retry_at: Optional[float] = None
        self.driver_reconnects = 0       # reopen()s done by this worker after a loss
        self.opened_once = False
        self.anchored = threading.Event()
        self.offset: Optional[int] = None
        self.clock_error: Optional[float] = None
        self.resyncs = 0
        self.samples_window = 0
        self.window_start = time.monotonic()
        self.window_streaming = False
        self.counters = _Counters()
        self._diag_prev: Dict[str, int] = {}     # counter totals at the last diagnostics
        # anchoring / drift state
        self._hold: List[SampleBlock] = []
        self._anchor_t0 = math.inf
        self._first_data: Optional[float] = None
        self._drift_min = math.inf
        self._drift_start = 0.0

    # -- control
    def open_now(self) -> None:
        """Open the source in the calling thread (configure); raises SourceError."""
        self.source.open()
        self._opened()

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"source-{self.binding.label}")
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self.close()
        self.assembler.mark_read(self.binding.columns, time.monotonic(), False)

    def close(self) -> None:
        try:
            self.source.close()
        except Exception as exc:  # noqa: BLE001 - closing must not raise
            self._log("warn", f"{self.binding.label}: close failed: {exc}")
        with self.lock:
            self.is_open = False
            if self.state != "backoff":
                self.state = "closed"

    # -- internals
    def _opened(self) -> None:
        with self.lock:
            if self.opened_once:
                self.driver_reconnects += 1
            self.opened_once = True
            self.is_open = True
            self.state = "anchoring"
            self.retry_at = None
            self._hold = []
            self._anchor_t0 = math.inf
            self._first_data = None
            self.window_streaming = False
            self.anchored.clear()

    def _lost(self, what: str) -> None:
        delay = self.backoff.next()
        try:
            self.source.close()
        except Exception:  # noqa: BLE001
            pass
        with self.lock:
            was_open = self.is_open
            self.is_open = False
            self.state = "backoff"
            self.last_error = what
            self.retry_at = time.monotonic() + delay
            self.window_streaming = False
            self.anchored.clear()
        self.assembler.mark_read(self.binding.columns, time.monotonic(), False)
        if was_open:
            self._log("error", f"{self.binding.label} ({self.binding.hardware_id}): {what}; "
                      f"reconnecting in {delay:.2f} s")
        self._stop.wait(delay)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._step()
            except Exception:  # noqa: BLE001 - a bug must not silently end the thread
                self._log("error", f"{self.binding.label}: worker error:\n"
                          f"{traceback.format_exc()}")
                self._lost("internal error (see the log)")

    def _step(self) -> None:
        """One iteration: (re)open if needed, read, push, pace."""
        if not self.is_open:
            try:
                self.source.open()
            except SourceError as exc:
                self._lost(f"reopen failed: {exc}")
                return
            except Exception as exc:  # noqa: BLE001 - a driver must survive its device
                self._lost(f"reopen failed: {type(exc).__name__}: {exc}")
                return
            self._opened()
            self._log("info", f"{self.binding.label} ({self.binding.hardware_id}): "
                      "reconnected")
        t_start = time.monotonic()
        try:
            block = self.source.read(self.max_read, 0.05)
        except SourceError as exc:
            self._lost(f"connection lost: {exc}")
            return
        except Exception as exc:  # noqa: BLE001
            self._lost(f"read failed: {type(exc).__name__}: {exc}")
            return
        t_arr = time.monotonic()
        if block is not None and block.n_samples:
            self._on_block(block, t_arr)
        self.assembler.mark_read(self.binding.columns, t_arr, self.state == "streaming")
        if self.state == "streaming" and self.cfg.poll_period > 0:
            rest = self.cfg.poll_period - (time.monotonic() - t_start)
            if rest > 0:
                self._stop.wait(rest)

    def _on_block(self, block: SampleBlock, t_arr: float) -> None:
        k_last = block.first_index + block.n_samples - 1
        with self.lock:
            self.samples_window += block.n_samples
        if self.state == "anchoring":
            self._hold.append(block)
            self._anchor_t0 = min(self._anchor_t0, t_arr - k_last / self.rate)
            if self._first_data is None:
                self._first_data = t_arr
            if t_arr - self._first_data < self.cfg.anchor_window:
                return
            origin = self.assembler.set_origin(self._anchor_t0)
            offset = int(round((self._anchor_t0 - origin) * self.rate))
            held, self._hold = self._hold, []
            with self.lock:
                self.offset = offset
                self.state = "streaming"
                self.clock_error = 0.0
                self._drift_min = math.inf
                self._drift_start = t_arr
            self.backoff.reset()
            self.anchored.set()
            for b in held:
                self._push(b)
            return
        self._push(block)
        assert self.offset is not None
        lat = t_arr - self.assembler.time_of(k_last + self.offset)
        self._drift_min = min(self._drift_min, lat)
        if t_arr - self._drift_start >= DRIFT_WINDOW_S:
            err = self._drift_min
            with self.lock:
                self.clock_error = err
                if abs(err) > self.cfg.resync_threshold:
                    shift = int(round(err * self.rate))
                    if shift:
                        self.offset += shift
                        self.resyncs += 1
                        self._log("warn", f"{self.binding.label}: clock error "
                                  f"{err * 1e3:.1f} ms, resynchronised by {shift} samples")
            self._drift_min = math.inf
            self._drift_start = t_arr

    def _push(self, block: SampleBlock) -> None:
        assert self.offset is not None
        self.assembler.push(self.binding.columns, block.first_index + self.offset,
                            block.values, block.status)

    # -- diagnostics
    def take_window(self, now: float) -> Tuple[Optional[float], bool]:
        """(samples/s over the window since the last call, whether it was streaming all of
        it)."""
        with self.lock:
            dt = now - self.window_start
            n = self.samples_window
            full = self.window_streaming
            self.samples_window = 0
            self.window_start = now
            self.window_streaming = self.state == "streaming"
        return (n / dt if dt > 0 else None), full


# ============================================================================== ROS part

def _status_name(code: int) -> str:
    try:
        return Status(code).name
    except ValueError:
        return str(code)


def make_driver_class(role: str, msg_type: Any, fill_message: Callable[..., Any],
                      default_name: str):
    """Build the LifecycleNode subclass of a driver.

    ``fill_message(msg, cfg, block)`` fills the role-specific fields of ``msg`` (an instance of
    ``msg_type``) from an :class:`AssembledBlock`; header, sequence, first_sample_index and
    sample_period are set here.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
    from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_sensor_data)

    specs = parameter_specs(role)
    OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

    class Driver(LifecycleNode):
        ROLE = role
        MSG = msg_type

        def __init__(self, node_name: str = default_name, **kwargs: Any) -> None:
            super().__init__(node_name, **kwargs)
            for spec in specs:
                self.declare_parameter(spec.name, spec.default, ParameterDescriptor(
                    description=spec.description, dynamic_typing=True))
            self.cfg: Optional[DriverConfig] = None
            self.workers: List[SourceWorker] = []
            self.assembler: Optional[BlockAssembler] = None
            self.noise: Optional[NoiseMeter] = None
            self._pub = None
            self._active = threading.Event()
            self._stop_asm = threading.Event()
            self._asm_thread: Optional[threading.Thread] = None
            self._t_open_ns: Optional[int] = None
            self._seq = 0
            self._published = 0
            self._published_window = 0
            self._assembled = 0
            self._incomplete = 0
            self._missing = None
            self._status_pub_counts: Dict[int, int] = {}
            self._lifecycle_label = "unconfigured"
            self._configure_error = ""
            self._device_failure = False
            self._lock = threading.Lock()
            self._window_t = time.monotonic()
            self._autostart_backoff: Optional[Backoff] = None
            self._autostart_timer = None
            self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
            self._wrap_change_state_service()

        # ---------------------------------------------------------------- helpers
        def _wrap_change_state_service(self) -> None:
            """An invalid transition request must answer success=False, not kill the node."""
            srv = getattr(self, "_service_change_state", None)
            if srv is None:
                return
            inner = srv.callback

            def callback(req, resp):
                try:
                    return inner(req, resp)
                except Exception as exc:  # noqa: BLE001 - RCLError: transition not valid now
                    self.get_logger().warning(f"change_state {req.transition.id}/"
                                           f"'{req.transition.label}' refused: {exc}")
                    resp.success = False
                    return resp
            srv.callback = callback

        def _log(self, level: str, text: str) -> None:
            # one call site per severity: rclpy refuses a severity change at one call site
            lg = self.get_logger()
            if level == "error":
                lg.error(text)
            elif level == "warn":
                lg.warning(text)
            else:
                lg.info(text)

        def _params(self) -> Dict[str, Any]:
            return {s.name: self.get_parameter(s.name).value for s in specs}

        def _unknown_overrides(self) -> List[str]:
            overrides = getattr(self, "_parameter_overrides", {}) or {}
            known = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
            return sorted(n for n in overrides
                          if n not in known and not n.startswith("qos_overrides."))

        def _qos(self, cfg: DriverConfig):
            if cfg.qos == "reliable":
                return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=cfg.qos_depth,
                                  reliability=ReliabilityPolicy.RELIABLE)
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=cfg.qos_depth,
                              reliability=qos_profile_sensor_data.reliability,
                              durability=qos_profile_sensor_data.durability)

        def _guard(self, name: str, fn: Callable[[], Any]):
            try:
                return fn()
            except Exception:  # noqa: BLE001 - rclpy swallows exceptions of transitions
                self.get_logger().error(f"{name} failed:\n{traceback.format_exc()}")
                self._teardown()
                return TransitionCallbackReturn.ERROR

        # ---------------------------------------------------------------- lifecycle
        def on_configure(self, state):
            return self._guard("configure", self._configure)

        def _configure(self):
            self._configure_error = ""
            self._device_failure = False
            unknown = self._unknown_overrides()
            try:
                if unknown:
                    raise ParameterError(unknown[0], "unknown parameter (a typo?); known: "
                                         + ", ".join(s.name for s in specs))
                cfg = build_driver_config(role, self._params())
            except ParameterError as exc:
                return self._fail_configure(f"invalid parameter: {exc}")
            except Exception as exc:  # noqa: BLE001 - e.g. the simulated run failed
                return self._fail_configure(f"cannot build the sources: "
                                            f"{type(exc).__name__}: {exc}")
            self.cfg = cfg
            self.assembler = BlockAssembler(len(cfg.channels), cfg.sample_rate,
                                            cfg.block_length, cfg.max_latency)
            self.noise = NoiseMeter(len(cfg.channels))
            self._missing = np.zeros(len(cfg.channels), dtype=np.int64)
            self.workers = [SourceWorker(b, self.assembler, cfg, self._log)
                            for b in cfg.bindings]
            errors: List[str] = [""] * len(self.workers)

            def open_one(i: int) -> None:
                try:
                    self.workers[i].open_now()
                except Exception as exc:  # noqa: BLE001
                    errors[i] = f"{type(exc).__name__}: {exc}"

            threads = [threading.Thread(target=open_one, args=(i,), daemon=True)
                       for i in range(len(self.workers))]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            failed = [(w, e) for w, e in zip(self.workers, errors) if e]
            if failed:
                self._device_failure = True
                return self._fail_configure("; ".join(
                    f"{w.binding.label} ({w.binding.hardware_id}): {e}" for w, e in failed))
            for w in self.workers:
                w.start()
            deadline = time.monotonic() + cfg.data_timeout + cfg.anchor_window
            for w in self.workers:
                if not w.anchored.wait(max(0.0, deadline - time.monotonic())):
                    self._device_failure = True
                    return self._fail_configure(
                        f"{w.binding.label} ({w.binding.hardware_id}): no data within "
                        f"{cfg.data_timeout:g} s ({w.last_error or 'device silent'})")
            self.assembler.start(time.monotonic())
            self._t_open_ns = None
            self._anchor_stamps()
            self._seq = 0
            self._pub = self.create_lifecycle_publisher(msg_type, cfg.topic, self._qos(cfg))
            self._stop_asm.clear()
            self._asm_thread = threading.Thread(target=self._assemble_loop, daemon=True,
                                                name="assembler")
            self._asm_thread.start()
            self._reset_diag_timer(cfg.diagnostics_period)
            self._lifecycle_label = "inactive"
            self.get_logger().info(
                f"configured: {len(cfg.channels)} channel(s) {cfg.channels} from "
                f"{cfg.source_kind} at {cfg.sample_rate:g} Hz, {cfg.block_length} samples per "
                f"message ({cfg.block_rate:g} Hz) on '{self.resolve_topic_name(cfg.topic)}'")
            return TransitionCallbackReturn.SUCCESS

        def _fail_configure(self, message: str):
            self._configure_error = message
            self.get_logger().error(f"configure failed: {message}")
            self._teardown()
            return TransitionCallbackReturn.FAILURE

        def on_activate(self, state):
            def go():
                ret = super(Driver, self).on_activate(state)   # enables the publisher first
                if ret == TransitionCallbackReturn.SUCCESS:
                    self._active.set()
                    self._lifecycle_label = "active"
                return ret
            return self._guard("activate", go)

        def on_deactivate(self, state):
            def go():
                self._active.clear()
                self._lifecycle_label = "inactive"
                return super(Driver, self).on_deactivate(state)
            return self._guard("deactivate", go)

        def on_cleanup(self, state):
            def go():
                self._teardown()
                self._lifecycle_label = "unconfigured"
                return TransitionCallbackReturn.SUCCESS
            return self._guard("cleanup", go)

        def on_shutdown(self, state):
            def go():
                self._teardown()
                self._lifecycle_label = "finalized"
                return TransitionCallbackReturn.SUCCESS
            return self._guard("shutdown", go)

        def on_error(self, state):
            self._teardown()
            self._lifecycle_label = "unconfigured"
            return TransitionCallbackReturn.SUCCESS

        def _teardown(self) -> None:
            """Stop threads, close sources, drop the publisher (idempotent)."""
            self._active.clear()
            self._stop_asm.set()
            if self.assembler is not None:
                with self.assembler.cond:
                    self.assembler.cond.notify_all()
            if self._asm_thread is not None:
                self._asm_thread.join(5.0)
                self._asm_thread = None
            for w in self.workers:
                w.stop()
            self.workers = []
            if self._pub is not None:
                self.destroy_lifecycle_publisher(self._pub)
                self._pub = None
            self.assembler = None

        # ---------------------------------------------------------------- autostart
        def autostart(self) -> None:
            """Configure + activate when the ``autostart`` parameter is true. A device that
            cannot be opened is retried with backoff; a parameter error is not."""
            if not bool(self.get_parameter("autostart").value):
                return
            self._autostart_backoff = Backoff(0.5, 10.0)
            self._autostart_step()

        def _autostart_step(self) -> None:
            if self._autostart_timer is not None:
                self.destroy_timer(self._autostart_timer)
                self._autostart_timer = None
            if self._lifecycle_label == "unconfigured":
                if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                    if self._device_failure and self._autostart_backoff is not None:
                        delay = self._autostart_backoff.next()
                        self.get_logger().warning(f"autostart: retrying configure in "
                                                  f"{delay:.1f} s")
                        self._autostart_timer = self.create_timer(delay, self._autostart_step)
                    return
            if self._lifecycle_label == "inactive":
                self.trigger_activate()

        # ---------------------------------------------------------------- publishing
        def _assemble_loop(self) -> None:
            asm = self.assembler
            assert asm is not None
            while not self._stop_asm.is_set():
                now = time.monotonic()
                for block in asm.pop_ready(now):
                    self._emit(block)
                deadline = asm.next_deadline()
                wait = 0.05 if deadline is None else min(0.05, max(0.0, deadline - now))
                with asm.cond:
                    if self._stop_asm.is_set():
                        break
                    asm.cond.wait(wait if wait > 0 else 0.001)

        def _anchor_stamps(self) -> bool:
            """t_open on the node clock: now minus the host time elapsed since t_open. With
            use_sim_time and no /clock yet (time 0) it is taken later, at the first block
            after the clock started; until then blocks are stamped from 0."""
            asm = self.assembler
            if asm is None or asm.t_open is None:
                return False
            now_ns = self.get_clock().now().nanoseconds
            if now_ns <= 0:
                return False
            self._t_open_ns = now_ns - int(round((time.monotonic() - asm.t_open) * 1e9))
            return True

        def _emit(self, block: AssembledBlock) -> None:
            cfg = self.cfg
            assert cfg is not None
            if self._t_open_ns is None and not self._anchor_stamps():
                if not getattr(self, "_warned_clock", False):
                    self._warned_clock = True
                    self.get_logger().warning("the node clock reads 0 (use_sim_time without "
                                              "/clock?): stamping from 0 until it runs")
            with self._lock:
                self._assembled += 1
                self._incomplete += int(not block.complete)
                self._missing += block.missing
                codes, counts = np.unique(block.status, return_counts=True)
                for c, n in zip(codes.tolist(), counts.tolist()):
                    self._status_pub_counts[c] = self._status_pub_counts.get(c, 0) + n
            if self.noise is not None:
                self.noise.add(block.values)
            if not self._active.is_set() or self._pub is None:
                return
            from builtin_interfaces.msg import Time
            msg = msg_type()
            t_ns = (self._t_open_ns or 0) + int(round(block.first_index * 1e9 /
                                                      cfg.sample_rate))
            msg.header.stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
            msg.header.frame_id = cfg.frame_id
            msg.sequence = self._seq
            msg.first_sample_index = block.first_index
            msg.sample_period = 1.0 / cfg.sample_rate
            fill_message(msg, cfg, block)
            try:
                self._pub.publish(msg)
            except Exception as exc:  # noqa: BLE001 - publisher destroyed during cleanup
                if not self._stop_asm.is_set():
                    self.get_logger().error(f"publish failed: {exc}")
                return
            self._seq += 1
            with self._lock:
                self._published += 1
                self._published_window += 1

        # ---------------------------------------------------------------- diagnostics
        def _reset_diag_timer(self, period: float) -> None:
            if abs(self._diag_timer.timer_period_ns - period * 1e9) > 1:
                self.destroy_timer(self._diag_timer)
                self._diag_timer = self.create_timer(period, self._publish_diagnostics)

        def _publish_diagnostics(self) -> None:
            try:
                arr = DiagnosticArray()
                arr.header.stamp = self.get_clock().now().to_msg()
                arr.status = self._diagnostics()
                self._diag_pub.publish(arr)
            except Exception:  # noqa: BLE001 - diagnostics must never kill the node
                self.get_logger().error(f"diagnostics failed:\n{traceback.format_exc()}")

        def _diagnostics(self) -> list:
            now = time.monotonic()
            name = self.get_fully_qualified_name()
            cfg = self.cfg
            kv = lambda k, v: KeyValue(key=k, value=str(v))  # noqa: E731
            node = DiagnosticStatus(name=f"{name}: driver", hardware_id=name)
            node.values = [kv("lifecycle state", self._lifecycle_label)]
            out = [node]
            if cfg is None or self.assembler is None:
                if self._configure_error:
                    node.level, node.message = ERROR, f"configure failed: " \
                                                      f"{self._configure_error}"
                else:
                    node.level, node.message = OK, self._lifecycle_label
                return out
            dt = max(1e-9, now - self._window_t)
            self._window_t = now
            with self._lock:
                blocks_rate = self._published_window / dt
                self._published_window = 0
                missing = self._missing.copy()
                status_counts = dict(self._status_pub_counts)
                published, assembled, incomplete = (self._published, self._assembled,
                                                    self._incomplete)
            noise = self.noise.take() if self.noise is not None else []
            late = self.assembler.late.copy()
            node.values += [
                kv("topic", self.resolve_topic_name(cfg.topic)),
                kv("source", cfg.source_kind), kv("channels", ",".join(cfg.channels)),
                kv("expected rate (Hz)", f"{cfg.sample_rate:g}"),
                kv("block length", cfg.block_length),
                kv("expected message rate (Hz)", f"{cfg.block_rate:g}"),
                kv("message rate (Hz)", f"{blocks_rate:.2f}"),
                kv("messages published", published), kv("blocks assembled", assembled),
                kv("blocks published by deadline", incomplete),
                kv("next sequence", self._seq),
            ]
            for c, ch in enumerate(cfg.channels):
                node.values += [kv(f"{ch}: missing samples (DROPOUT)", int(missing[c])),
                                kv(f"{ch}: late samples dropped", int(late[c]))]
                if c < len(noise) and noise[c] is not None:
                    node.values.append(kv(f"{ch}: noise estimate", f"{noise[c]:.3e}"))
            node.values += [kv(f"status {_status_name(k)}", v)
                            for k, v in sorted(status_counts.items())]
            node.level, node.message = OK, f"{self._lifecycle_label}, publishing" \
                if self._active.is_set() else f"{self._lifecycle_label}, not publishing"
            for w in list(self.workers):
                out.append(self._worker_status(w, cfg, now, name, kv))
            worst = max(s.level for s in out[1:]) if len(out) > 1 else OK
            if worst > OK:
                node.level = max(node.level, WARN)
                bad = [s.name.split(": ", 1)[-1] for s in out[1:] if s.level > OK]
                node.message += f"; problems: {', '.join(bad)}"
            return out

        def _worker_status(self, w: SourceWorker, cfg: DriverConfig, now: float, name: str,
                           kv) -> Any:
            st = w.source.stats
            totals = w.counters.update(st)
            status_totals = w.counters.status_totals(st)
            rate, full = w.take_window(now)
            s = DiagnosticStatus(name=f"{name}: {w.binding.label}",
                                 hardware_id=w.binding.hardware_id)
            with w.lock:
                connected, state, last_error = w.is_open, w.state, w.last_error
                retry_at, clock_error, resyncs = w.retry_at, w.clock_error, w.resyncs
                reconnects = w.driver_reconnects
            prev = w._diag_prev
            w._diag_prev = dict(totals)
            new_corrupt = totals["frames_corrupt"] - prev.get("frames_corrupt", 0)
            new_lost = totals["samples_lost"] - prev.get("samples_lost", 0)
            new_bytes = totals["bytes_dropped"] - prev.get("bytes_dropped", 0)
            s.values = [
                kv("connected", connected), kv("state", state),
                kv("expected rate (Hz)", f"{cfg.sample_rate:g}"),
                kv("actual rate (Hz)", f"{rate:.2f}" if rate is not None and full else "n/a"),
                kv("samples", totals["samples"]), kv("frames ok", totals["frames_ok"]),
                kv("frames corrupt", totals["frames_corrupt"]),
                kv("bytes dropped", totals["bytes_dropped"]),
                kv("samples lost", totals["samples_lost"]),
                kv("reconnects", reconnects + totals["reconnects"]),
                kv("clock error (ms)", "n/a" if clock_error is None
                   else f"{clock_error * 1e3:.2f}"),
                kv("resyncs", resyncs), kv("last error", last_error or st.last_error or ""),
            ]
            s.values += [kv(f"status {_status_name(k)}", v) for k, v in status_totals.items()]
            problems = []
            level = OK
            if not connected:
                level = ERROR
                wait = "" if retry_at is None else f", retry in {max(0.0, retry_at - now):.1f} s"
                problems.append(f"disconnected ({last_error}){wait}")
            else:
                if full and rate is not None and \
                        abs(rate - cfg.sample_rate) > cfg.rate_tolerance * cfg.sample_rate:
                    level = WARN
                    problems.append(f"rate {rate:.1f} Hz, expected {cfg.sample_rate:g} Hz")
                if new_corrupt or new_bytes:
                    level = WARN
                    problems.append(f"{new_corrupt} corrupt frame(s), {new_bytes} byte(s) "
                                    "dropped in the last period")
                if new_lost:
                    level = WARN
                    problems.append(f"{new_lost} sample(s) lost in the last period")
                if state == "anchoring":
                    problems.append("placing on the time axis")
            s.level = level
            s.message = "; ".join(problems) if problems else "streaming"
            return s

        # ---------------------------------------------------------------- shutdown
        def shutdown_driver(self) -> None:
            self._teardown()

    Driver.__name__ = Driver.__qualname__ = f"{role.capitalize()}Driver"
    return Driver


# ============================================================================== main loop

def run_driver(make_node: Callable[[], Any], args: Optional[Sequence[str]] = None) -> int:
    """The process of a driver (see vbi_ros/nodes/process.py): autostart if asked, spin until
    SIGINT/SIGTERM, close the devices, exit 0."""
    from .process import run_node

    def stop(node, executor) -> int:  # noqa: ARG001
        node.shutdown_driver()
        return 0

    return run_node("driver", make_node, args, on_start=lambda node: node.autostart(), on_stop=stop,
                    on_crash=lambda node: node.shutdown_driver())
