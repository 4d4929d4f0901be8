"""The simulated rig: a physics run served in real time through the device emulators.

No rclpy. Three layers:

:class:`RunPlayback` (precomputed, pure data)
    ``vbi_ros.model.simulate`` is run once for a scenario with the output points at the
    displacement sensors' positions and the solver's end extended by ``decay_s`` (the plate's
    free vibration after the last axle left, computed by the same solver). The vibrometer's
    signal comes from ``vbi_ros.analysis.vibrometer_signal`` (spikes at entry / exit /
    supports, push ringing, falling off the track, dropouts, noise) driven by each car's motion
    from the scenario. Run time ``t`` (s) is the scenario's time; ``displacement_at(t)`` is
    linear interpolation of the solver's history: 0 before ``t = 0`` (no car yet, plate at
    rest) and, after the extended run, the last value fading as ``exp(-(t - t_end) / 0.2 s)``.
    ``vibrometer_at(t)`` holds the nearest generated sample; outside the cars' streams there is
    no car in the beam: status DROPOUT. The true car speed stays available
    (``true_speed_at``) as ground truth.

:class:`RunClock`
    maps host time (``time.monotonic()``) to run time: run ``t = 0`` is ``t0`` (the wall-clock
    start plus ``start_delay``); with ``loop`` the run repeats every ``period`` = run length +
    ``loop_gap`` (the gap is rest).

:class:`SimulatedRig`
    the default wiring of the real rig: one :class:`OptoNcdtPtyEmulator` per displacement
    sensor (ILD1402 binary protocol at 1500 Hz, 14-bit codes over a 20 mm measuring range:
    LSB = 1.25 um; Gaussian noise 2 um = the ILD1402-20's resolution, 0.01 % FSO) and a
    :class:`LabJackModbusServer` whose AIN0 carries the vibrometer controller's velocity
    voltage ``U = v / k`` (range factor k = 1000 mm/s/V, clipped at the +-10 V rail, so a
    spike beyond 9.9 V reads OUT_OF_RANGE through the analog conversion; flagged focus losses
    are served as NaN, the stand-in for the controller's signal-loss output). The emulators'
    ground truth (``truth()`` / ``served()``) is kept; :meth:`SimulatedRig.run_time_of_sensor`
    maps an emulator's sample times to run time.

    Range factor: the rig's cars run at 1.0 - 2.6 m/s; 125 mm/s/V would put 2.5 m/s at 20 V,
    beyond a +-10 V output, so the default is the controller's 1000 mm/s/V range (2.5 V).

    Vibrometer rate: the LabJack backend polls in software, one Modbus round trip per sample.
    Measured on the 2-core CI machine under load (load average ~11, client and server in two
    processes): 1000 Hz delivered 567 samples/s (43 % of the ticks skipped), 500 Hz 391/s
    (22 %), 200 Hz 192/s (4 %), for 10-15 % of a core in the client. The default is therefore
    200 Hz (Nyquist 100 Hz: above the artefacts' 15-60 Hz ringing; the speed itself changes
    over seconds). A rig that needs more uses LabJack stream mode or the dSPACE UDP path.

:class:`SimulatedSource` (``source: simulated`` of the drivers)
    the same playback sampled in-process, without emulators or protocols: noise and
    quantisation are applied in Python. Its run clock follows the UNIX time (loop phase =
    time since the epoch modulo the period), so two drivers with the same scenario agree on
    where the car is without talking to each other.

Rig layout: sensor names and positions (and the vibrometer's direction) come from the rig
description through ``source_factory.rig_defaults`` / ``rig_vibrometer``
(``vbi_ros.rig.load_rig``, config/rig.yaml: sensors D1...D4 at the mid-spans, the vibrometer at
the far end looking back at the approaching car, so its reading, positive = receding, is
``-v``: the emulated voltage is ``U = sign * v / k`` with the rig's sign, and the driver's
``sign`` parameter (default: the same rig value) turns it back into the forward speed).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import tempfile
import threading
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from vbi_ros.devices.source import (SampleBlock, SampleSource, SourceError, SourceStats, Status,
                                    channel_names)

DISPLACEMENT_PROTOCOL = "ILD1402"
DISPLACEMENT_RATE = 1500.0
MEASURING_RANGE = 0.020            # m (ILD1402-20; configurable)
SENSOR_NOISE = 2e-6                # m
RANGE_FACTOR = 1000.0              # mm/s/V
VIBROMETER_RATE = 200.0            # Hz, LabJack software-timed polling (see module doc)
VIBROMETER_AIN = 0
RAIL_V = 10.0
FADE_TAU = 0.2                     # s, fade of the residual vibration after the extended run
CACHE_VERSION = 1


# ============================================================================ playback

@dataclasses.dataclass
class RunPlayback:
    """A precomputed run (see the module docstring). Times are run times (s)."""

    name: str
    sensor_names: List[str]
    positions: np.ndarray
    t: np.ndarray                      # (n_t,) solver time grid, starts at 0
    displacement: np.ndarray           # (n_t, n_sensors) m, upward positive
    vib_t0: float                      # run time of vibrometer sample 0
    vib_rate: float
    vib_v: np.ndarray                  # m/s; NaN where vib_status != OK
    vib_status: np.ndarray             # uint8 Status
    vib_true: np.ndarray               # true speed of the car in the beam (NaN: none)
    events: List[Tuple[float, str]] = dataclasses.field(default_factory=list)
    fade_tau: float = FADE_TAU

    @property
    def t_begin(self) -> float:
        """Earliest run time with content (the vibrometer may see the car before t = 0)."""
        return min(0.0, self.vib_t0)

    @property
    def t_end(self) -> float:
        """Run time at which the run is over (plate decayed, no car in the beam)."""
        vib_end = self.vib_t0 + (self.vib_v.size - 1) / self.vib_rate if self.vib_v.size else 0.0
        return max(float(self.t[-1]), vib_end)

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_names)

    def displacement_at(self, t_run: Any) -> np.ndarray:
        """(n, n_sensors) displacement at run times ``t_run`` (m)."""
        t = np.atleast_1d(np.asarray(t_run, dtype=float))
        out = np.zeros((t.size, self.n_sensors))
        t_last = float(self.t[-1])
        inside = (t >= 0.0) & (t <= t_last)
        after = t > t_last
        for c in range(self.n_sensors):
            if inside.any():
                out[inside, c] = np.interp(t[inside], self.t, self.displacement[:, c])
            if after.any():
                out[after, c] = self.displacement[-1, c] * np.exp(
                    -(t[after] - t_last) / self.fade_tau)
        return out

    def _vib_index(self, t: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        k = np.rint((t - self.vib_t0) * self.vib_rate).astype(np.int64)
        inside = (k >= 0) & (k < self.vib_v.size)
        return np.clip(k, 0, max(0, self.vib_v.size - 1)), inside

    def vibrometer_at(self, t_run: Any) -> Tuple[np.ndarray, np.ndarray]:
        """(speed m/s, status) the vibrometer reports at run times ``t_run``."""
        t = np.atleast_1d(np.asarray(t_run, dtype=float))
        k, inside = self._vib_index(t)
        v = np.full(t.size, np.nan)
        st = np.full(t.size, int(Status.DROPOUT), dtype=np.uint8)
        if self.vib_v.size:
            v[inside] = self.vib_v[k[inside]]
            st[inside] = self.vib_status[k[inside]]
        return v, st

    def true_speed_at(self, t_run: Any) -> np.ndarray:
        """Ground truth: the speed of the car in the vibrometer's beam (NaN: no car)."""
        t = np.atleast_1d(np.asarray(t_run, dtype=float))
        k, inside = self._vib_index(t)
        out = np.full(t.size, np.nan)
        if self.vib_true.size:
            out[inside] = self.vib_true[k[inside]]
        return out

    @classmethod
    def from_functions(cls, name: str, sensors: Sequence[Tuple[str, float]],
                       displacement: Callable[[np.ndarray], np.ndarray],
                       speed: Optional[Callable[[np.ndarray], np.ndarray]], duration: float, *,
                       rate: float = 4000.0, vib_rate: float = 2000.0) -> "RunPlayback":
        """A synthetic run tabulated from functions of run time (tests, demos):
        ``displacement(t) -> (n, n_sensors)`` m, ``speed(t) -> (n,)`` m/s (NaN: DROPOUT)."""
        t = np.arange(int(math.ceil(duration * rate)) + 1) / rate
        disp = np.asarray(displacement(t), dtype=float).reshape(t.size, len(sensors))
        if speed is None:
            tv, v = np.zeros(0), np.zeros(0)
        else:
            tv = np.arange(int(math.ceil(duration * vib_rate)) + 1) / vib_rate
            v = np.asarray(speed(tv), dtype=float).reshape(tv.size)
        st = np.where(np.isfinite(v), int(Status.OK), int(Status.DROPOUT)).astype(np.uint8)
        return cls(name, [str(n) for n, _ in sensors], np.array([x for _, x in sensors], float),
                   t, disp, 0.0, float(vib_rate), v, st, v.copy())

    # -- persistence (the run cache)
    def save(self, path: str) -> None:
        np.savez_compressed(
            path, name=self.name, sensor_names=np.array(self.sensor_names),
            positions=self.positions, t=self.t, displacement=self.displacement,
            vib=np.array([self.vib_t0, self.vib_rate, self.fade_tau]), vib_v=self.vib_v,
            vib_status=self.vib_status, vib_true=self.vib_true,
            events=json.dumps([[float(a), str(b)] for a, b in self.events]))

    @classmethod
    def load(cls, path: str) -> "RunPlayback":
        with np.load(path, allow_pickle=False) as z:
            vib = z["vib"]
            return cls(str(z["name"]), [str(s) for s in z["sensor_names"]], z["positions"],
                       z["t"], z["displacement"], float(vib[0]), float(vib[1]), z["vib_v"],
                       z["vib_status"].astype(np.uint8), z["vib_true"],
                       [(float(a), str(b)) for a, b in json.loads(str(z["events"]))],
                       float(vib[2]))


def _cache_dir() -> str:
    base = os.environ.get("VBI_ROS_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "vbi_ros")
    return os.path.join(base, "sim_runs")


def build_playback(scenario: Union[str, Mapping[str, Any]],
                   sensors: Optional[Sequence[Tuple[str, float]]] = None, *,
                   decay_s: float = 2.0, vib_rate: float = 2000.0, pre_s: float = 0.3,
                   post_s: float = 0.5, artefacts: Any = None, seed: int = 0,
                   beam_looks: Optional[str] = None, cache: bool = True) -> RunPlayback:
    """Precompute a run of ``scenario`` (path or scenario dict) at ``sensors`` ((name, x) in
    m; default: the rig's). ``beam_looks`` ("+x" / "-x", default: the rig's vibrometer)
    decides which car the vibrometer sees when two are on the track: looking back against the
    travel ("-x", at the exit end) the car further ahead hides the one behind it; looking
    along it ("+x") the car that came last. Results are cached by content in
    ``$VBI_ROS_CACHE`` (``~/.cache/vbi_ros/sim_runs``) when ``cache`` and no custom
    ``artefacts`` are given."""
    from vbi_ros.nodes.source_factory import rig_defaults, rig_vibrometer

    if sensors is None:
        sensors = list(rig_defaults().items())
    if beam_looks is None:
        beam_looks = "+x" if rig_vibrometer()[2] > 0 else "-x"
    if beam_looks not in ("+x", "-x"):
        raise ValueError(f"beam_looks must be '+x' or '-x', got {beam_looks!r}")
    sensors = [(str(n), float(x)) for n, x in sensors]
    key = None
    if cache and artefacts is None:
        if isinstance(scenario, str):
            with open(scenario, "rb") as fh:
                content = fh.read().decode("utf-8", "replace")
        else:
            content = json.dumps(scenario, sort_keys=True, default=str)
        key = hashlib.sha256(json.dumps(
            [CACHE_VERSION, content, sensors, decay_s, vib_rate, pre_s, post_s, seed,
             beam_looks]
        ).encode()).hexdigest()[:24]
        path = os.path.join(_cache_dir(), f"{key}.npz")
        if os.path.exists(path):
            try:
                return RunPlayback.load(path)
            except Exception:  # noqa: BLE001 - a damaged cache entry is recomputed
                pass
    pb = _compute_playback(scenario, sensors, decay_s=decay_s, vib_rate=vib_rate, pre_s=pre_s,
                           post_s=post_s, artefacts=artefacts, seed=seed,
                           beam_looks=beam_looks)
    if key is not None:
        try:
            os.makedirs(_cache_dir(), exist_ok=True)
            tmp = os.path.join(_cache_dir(), f".{key}.{os.getpid()}.npz")
            pb.save(tmp)
            os.replace(tmp, os.path.join(_cache_dir(), f"{key}.npz"))
        except OSError:
            pass
    return pb


def _compute_playback(scenario, sensors, *, decay_s, vib_rate, pre_s, post_s, artefacts,
                      seed, beam_looks="-x") -> RunPlayback:
    from vbi_ros.analysis import vibrometer_signal as vsig
    from vbi_ros.model import load_scenario, parse_scenario, simulate
    from vbi_ros.model.vehicles import ConstantAcceleration

    sc = load_scenario(scenario) if isinstance(scenario, str) else parse_scenario(dict(scenario))
    positions = np.array([x for _, x in sensors], dtype=float)
    length = sc.structure.length
    bad = [n for n, x in sensors if not 0.0 <= x <= length]
    if bad:
        raise ValueError(f"sensor(s) {bad} are off the structure (0 ... {length} m)")
    vs = sc.vehicle_set()
    settings = sc.settings
    if settings.t_end is None:
        settings = dataclasses.replace(settings, t_end=vs.time_all_left(length) + decay_s)
    sc = dataclasses.replace(sc, points=positions, settings=settings)
    run = simulate(sc)

    # the vibrometer: one stream per train (a root vehicle and its followers)
    rng = np.random.default_rng(seed)
    art = artefacts if artefacts is not None else vsig.ArtefactConfig()
    art = dataclasses.replace(art, full_scale=1e9)      # saturation: the analog chain's job
    spans = sc.structure.spans
    geo_span = float(np.mean(spans))
    dt = 1.0 / vib_rate
    segments = []
    events: List[Tuple[float, str]] = []
    for i, v in enumerate(vs.vehicles):
        if v.follows is not None:
            continue
        members = [i] + [j for j in range(len(vs.vehicles)) if vs.root_motion(j)[0]
                         is v.motion and j != i]
        offs = []
        for j in members:
            off = vs.root_motion(j)[1]
            offs += list(vs.vehicles[j].axle_offsets + off)
        front, rear = max(offs), min(offs)
        motion = v.motion
        t_entry = float(motion.time_at(-front))
        if not math.isfinite(t_entry):
            continue
        v0 = float(motion.speed(t_entry))
        a = float(motion.a) if isinstance(motion, ConstantAcceleration) else 0.0
        t_start = round((t_entry - pre_s) / dt) * dt
        geometry = vsig.PlateGeometry(span_length=geo_span, n_spans=len(spans),
                                      wheelbase=max(front - rear, 1e-3))
        try:
            sig = vsig.simulate_run(v0, a, sample_rate=vib_rate, t_start=t_start,
                                    pre_s=t_entry - t_start, post_s=post_s, geometry=geometry,
                                    artefacts=art, rng=rng)
        except ValueError:
            continue                               # the car stops on the plate: no stream
        segments.append(sig)
        events += [(float(te), f"{v.name}: {kind}") for te, kind in sig.events]
    if segments:
        g0 = min(s.t[0] for s in segments)
        g1 = max(s.t[-1] for s in segments)
        n = int(round((g1 - g0) * vib_rate)) + 1
        vib_v = np.full(n, np.nan)
        vib_st = np.full(n, int(Status.DROPOUT), dtype=np.uint8)
        vib_true = np.full(n, np.nan)
        # the visible car is written last: looking back (-x) the earlier car (further ahead)
        # hides the later one; looking along (+x) the later car hides the earlier one
        for s in sorted(segments, key=lambda s: s.t[0], reverse=beam_looks == "-x"):
            k0 = int(round((s.t[0] - g0) * vib_rate))
            k1 = min(n, k0 + s.t.size)
            m = k1 - k0
            vib_v[k0:k1], vib_st[k0:k1], vib_true[k0:k1] = s.v[:m], s.status[:m], s.v_true[:m]
    else:
        g0, vib_v, vib_st, vib_true = 0.0, np.zeros(0), np.zeros(0, np.uint8), np.zeros(0)
    return RunPlayback(sc.name, [n for n, _ in sensors], positions, np.asarray(run.t, float),
                       np.asarray(run.displacement, float), float(g0), float(vib_rate), vib_v,
                       vib_st, vib_true, sorted(events))


# ============================================================================== clocks

class RunClock:
    """Host time -> run time. Run ``t = 0`` at host time ``t0``; optionally repeating."""

    def __init__(self, t0: float, playback: RunPlayback, loop: bool = False,
                 loop_gap: float = 2.0) -> None:
        self.t0 = float(t0)
        self.t_begin = playback.t_begin
        self.period: Optional[float] = (playback.t_end - playback.t_begin + loop_gap) \
            if loop else None

    def run_time(self, t_host: Any) -> np.ndarray:
        tr = np.asarray(t_host, dtype=float) - self.t0
        if self.period is None:
            return tr
        return np.where(tr >= self.t_begin,
                        self.t_begin + np.mod(tr - self.t_begin, self.period), tr)

    def cycle(self, t_host: float) -> int:
        """Which repetition of the run host time ``t_host`` is in (0 = the first)."""
        tr = float(t_host) - self.t0
        if self.period is None or tr < self.t_begin:
            return 0
        return int((tr - self.t_begin) // self.period)


# ========================================================================= emulated rig

def _emulator_epoch(emu: Any, fallback: float) -> float:
    # TODO(emulators): OptoNcdtPtyEmulator has no public start time; its samples are at
    # ``_t_start + t``. The midpoint of start() is the fallback (error < the call's duration).
    t = getattr(emu, "_t_start", None)
    return float(t) if isinstance(t, float) and t > 0 else fallback


class SimulatedRig:
    """The emulated rig serving a :class:`RunPlayback` (see the module docstring)."""

    def __init__(self, playback: RunPlayback, *, start_delay: float = 1.0, loop: bool = False,
                 loop_gap: float = 2.0, protocol: str = DISPLACEMENT_PROTOCOL,
                 measuring_rate: float = DISPLACEMENT_RATE,
                 measuring_range: float = MEASURING_RANGE, noise_std: float = SENSOR_NOISE,
                 range_factor_mm_s_per_v: float = RANGE_FACTOR,
                 vibrometer_rate: float = VIBROMETER_RATE, vibrometer_ain: int = VIBROMETER_AIN,
                 vibrometer: bool = True, vibrometer_sign: Optional[int] = None,
                 host: str = "127.0.0.1", modbus_port: int = 0,
                 seed: int = 0, link_dir: Optional[str] = None,
                 emulator_options: Optional[Mapping[str, Any]] = None) -> None:
        self.playback = playback
        self.start_delay = float(start_delay)
        self.loop, self.loop_gap = bool(loop), float(loop_gap)
        self.protocol = protocol
        self.measuring_rate = float(measuring_rate)
        self.measuring_range = float(measuring_range)
        self.noise_std = float(noise_std)
        self.range_factor = float(range_factor_mm_s_per_v)
        self.vibrometer_rate = float(vibrometer_rate)
        self.vibrometer_ain = int(vibrometer_ain)
        self.with_vibrometer = bool(vibrometer)
        if vibrometer_sign is None:
            from vbi_ros.nodes.source_factory import rig_vibrometer
            vibrometer_sign = rig_vibrometer()[2]
        if vibrometer_sign not in (1, -1):
            raise ValueError(f"vibrometer_sign must be +1 or -1, got {vibrometer_sign!r}")
        self.vibrometer_sign = int(vibrometer_sign)
        self.host, self.modbus_port = host, int(modbus_port)
        self.seed = int(seed)
        self._link_dir_given = link_dir
        self.link_dir: Optional[str] = None
        self.emulator_options = dict(emulator_options or {})
        self.sensors: Dict[str, Any] = {}         # name -> OptoNcdtPtyEmulator
        self.epochs: Dict[str, float] = {}        # name -> host time of the emulator's t = 0
        self.server: Any = None
        self.server_epoch = 0.0
        self.clock: Optional[RunClock] = None

    # -- signal functions
    def _disp_fn(self, c: int, name: str) -> Callable[[np.ndarray], np.ndarray]:
        def fn(t):
            clock = self.clock
            assert clock is not None
            t_host = np.asarray(t, dtype=float) + self.epochs.get(name, 0.0)
            return self.playback.displacement_at(clock.run_time(t_host))[:, c]
        return fn

    def volts_at_run_time(self, t_run: Any) -> np.ndarray:
        """The vibrometer controller's output voltage at run times (NaN: signal lost):
        ``U = sign * v / k`` clipped at the rail."""
        v, st = self.playback.vibrometer_at(t_run)
        k = self.range_factor * 1e-3
        volts = np.clip(self.vibrometer_sign * v / k, -RAIL_V, RAIL_V)
        return np.where(st == int(Status.DROPOUT), np.nan, volts)

    def _volts_fn(self) -> Callable[[float], float]:
        def fn(t: float) -> float:
            clock = self.clock
            assert clock is not None
            return float(self.volts_at_run_time(clock.run_time(t + self.server_epoch))[0])
        return fn

    # -- lifecycle
    def start(self) -> "SimulatedRig":
        from vbi_ros.sim.emulators.labjack_modbus_server import LabJackModbusServer
        from vbi_ros.sim.emulators.optoncdt_pty import OptoNcdtPtyEmulator

        if self.clock is not None:
            return self
        self.link_dir = self._link_dir_given or tempfile.mkdtemp(prefix="vbi-sim-rig-")
        self.clock = RunClock(time.monotonic() + self.start_delay, self.playback, self.loop,
                              self.loop_gap)
        try:
            for c, name in enumerate(self.playback.sensor_names):
                emu = OptoNcdtPtyEmulator(
                    protocol=self.protocol, measuring_range=self.measuring_range,
                    measuring_rate=self.measuring_rate, displacement=self._disp_fn(c, name),
                    noise_std=self.noise_std, seed=self.seed + c,
                    link_dir=os.path.join(self.link_dir, name), **self.emulator_options)
                t_a = time.monotonic()
                emu.start()
                t_b = time.monotonic()
                self.epochs[name] = _emulator_epoch(emu, 0.5 * (t_a + t_b))
                self.sensors[name] = emu
            if self.with_vibrometer:
                self.server = LabJackModbusServer({self.vibrometer_ain: self._volts_fn()},
                                                  host=self.host, port=self.modbus_port,
                                                  seed=self.seed)
                self.server.start()
                self.server_epoch = time.monotonic() - self.server.now()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        for emu in self.sensors.values():
            try:
                emu.stop()
            except Exception:  # noqa: BLE001
                pass
        self.sensors = {}
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.link_dir is not None and self._link_dir_given is None:
            shutil.rmtree(self.link_dir, ignore_errors=True)
        self.link_dir = None
        self.clock = None

    def __enter__(self) -> "SimulatedRig":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- addresses and parameters
    @property
    def ports(self) -> Dict[str, str]:
        return {name: emu.port for name, emu in self.sensors.items()}

    @property
    def modbus_address(self) -> Tuple[str, int]:
        assert self.server is not None
        return self.server.host, int(self.server.port)

    def driver_parameters(self) -> Dict[str, Any]:
        """Params-file content for both drivers, wired to this rig. Sections are
        ``/**/<node>`` so that they apply in any namespace."""
        pb = self.playback
        out: Dict[str, Any] = {"/**/displacement_driver": {"ros__parameters": {
            "source": "serial",
            "channels": list(pb.sensor_names),
            "positions": [float(x) for x in pb.positions],
            "block_length": 30,
            "serial.ports": [self.sensors[n].port for n in pb.sensor_names],
            "serial.protocol": self.protocol,
            "serial.measuring_rate": self.measuring_rate,
        }}}
        if self.server is not None:
            host, port = self.modbus_address
            out["/**/vibrometer_driver"] = {"ros__parameters": {
                "source": "modbus",
                "channels": ["speed"],
                "block_length": max(1, int(round(self.vibrometer_rate / 20.0))),
                "modbus.host": host,
                "modbus.port": port,
                "modbus.sample_rate": self.vibrometer_rate,
                "modbus.ains": [self.vibrometer_ain],
                "modbus.kind": "vibrometer_velocity",
                "modbus.range_factor_mm_s_per_v": self.range_factor,
                "sign": float(self.vibrometer_sign),
            }}
        return out

    def params_yaml(self, autostart: Optional[bool] = None) -> str:
        import yaml

        params = self.driver_parameters()
        if autostart is not None:
            for section in params.values():
                section["ros__parameters"]["autostart"] = bool(autostart)
        return yaml.safe_dump(params, sort_keys=False, default_flow_style=None)

    # -- ground truth
    def run_time_now(self) -> float:
        assert self.clock is not None
        return float(self.clock.run_time(time.monotonic()))

    def run_time_of_sensor(self, name: str, t_emulator: Any) -> np.ndarray:
        """Run times of an emulator's sample times (``truth().t``)."""
        assert self.clock is not None
        return self.clock.run_time(np.asarray(t_emulator, float) + self.epochs[name])

    def sensor_truth(self, name: str):
        """The emulator's record (``EmulatorTruth``) of sensor ``name``."""
        return self.sensors[name].truth()

    def vibrometer_served(self):
        """The Modbus server's record of every read (``ServedRead`` list)."""
        return self.server.served() if self.server is not None else []


# ===================================================================== in-process source

_PLAYBACK_MEMO: Dict[Tuple[Any, ...], RunPlayback] = {}
_MEMO_LOCK = threading.Lock()


def _playback_for(path: str, positions: Sequence[Tuple[str, float]]) -> RunPlayback:
    key = (os.path.abspath(path), tuple(positions))
    with _MEMO_LOCK:
        pb = _PLAYBACK_MEMO.get(key)
    if pb is None:
        pb = build_playback(path, list(positions))
        with _MEMO_LOCK:
            _PLAYBACK_MEMO[key] = pb
    return pb


class SimulatedSource(SampleSource):
    """A driver source sampling a :class:`RunPlayback` in-process (``source: simulated``).

    ``role`` "displacement": channels = sensors (positions given), values = displacement +
    Gaussian noise, rounded to ``resolution``. "vibrometer": one channel, the vibrometer's
    reading (``sign`` times the speed, like the instrument: the driver's ``sign`` undoes it;
    default sign from the rig description) and status (+ noise). Paced by the host clock: ``read()`` returns the samples that
    fell due. The loop runs on the UNIX time (see the module docstring). The run is computed
    at the first ``open()`` (a few seconds; cached on disk afterwards).
    """

    def __init__(self, role: str, scenario: str, channels: Sequence[str],
                 positions: Sequence[float], sample_rate: float, *, loop_gap: float = 2.0,
                 noise_std: float = 0.0, resolution: float = 0.0, seed: int = 0,
                 sign: Optional[int] = None) -> None:
        if role not in ("displacement", "vibrometer"):
            raise ValueError(f"role must be displacement or vibrometer, got {role!r}")
        if not sample_rate > 0:
            raise ValueError(f"sample_rate must be > 0, got {sample_rate}")
        self.role = role
        self.scenario = scenario
        self.channels = channel_names(channels)
        self.positions = [float(p) for p in positions]
        if role == "vibrometer" and len(self.channels) != 1:
            raise ValueError("the vibrometer has one channel")
        self.sample_rate = float(sample_rate)
        if sign is None:
            from vbi_ros.nodes.source_factory import rig_vibrometer
            sign = rig_vibrometer()[2]
        self.sign = int(sign)
        self.loop_gap = float(loop_gap)
        self.noise_std = float(noise_std)
        self.resolution = float(resolution)
        self._rng = np.random.default_rng(seed)
        self._stats = SourceStats()
        self._playback: Optional[RunPlayback] = None
        self._open = False
        self._t0 = 0.0
        self._wall0 = 0.0
        self._k = 0

    @property
    def stats(self) -> SourceStats:
        return self._stats

    def open(self) -> None:
        if self._open:
            return
        if self._playback is None:
            from vbi_ros.nodes.source_factory import rig_defaults

            try:
                sensors = list(zip(self.channels, self.positions)) \
                    if self.role == "displacement" else list(rig_defaults().items())
                self._playback = _playback_for(self.scenario, sensors)
            except Exception as exc:  # noqa: BLE001
                raise SourceError(f"simulated run of {self.scenario}: {exc}") from exc
        self._t0 = time.monotonic()
        self._wall0 = time.time()
        if self._stats.samples or self._k:
            self._stats.reconnects += 1
        self._k = 0
        self._open = True
        self._stats.connected = True

    def close(self) -> None:
        self._open = False
        self._stats.connected = False

    def _run_time(self, wall: np.ndarray) -> np.ndarray:
        pb = self._playback
        assert pb is not None
        period = pb.t_end - pb.t_begin + self.loop_gap
        return pb.t_begin + np.mod(wall - pb.t_begin, period)

    def read(self, max_samples: int, timeout: float) -> Optional[SampleBlock]:
        if not self._open:
            raise SourceError("simulated source is not open")
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            due = int(math.floor((time.monotonic() - self._t0) * self.sample_rate)) + 1
            if due > self._k:
                break
            wait = min(deadline, self._t0 + self._k / self.sample_rate) - time.monotonic()
            if time.monotonic() >= deadline:
                return None
            time.sleep(max(0.0005, wait))
        n = min(int(max_samples), due - self._k)
        idx = self._k + np.arange(n)
        self._k += n
        tr = self._run_time(self._wall0 + idx / self.sample_rate)
        pb = self._playback
        assert pb is not None
        if self.role == "displacement":
            values = pb.displacement_at(tr)
            status = np.zeros(values.shape, dtype=np.uint8)
        else:
            v, st = pb.vibrometer_at(tr)
            values, status = self.sign * v[:, None], st[:, None]
        if self.noise_std > 0:
            values = values + self._rng.normal(0.0, self.noise_std, values.shape)
        if self.resolution > 0:
            values = np.round(values / self.resolution) * self.resolution
        values = np.where(status == int(Status.OK), values, np.nan)
        block = SampleBlock(int(idx[0]), values, status)
        self._stats.samples += n
        self._stats.frames_ok += n
        self._stats.count_status(block.status)
        return block
