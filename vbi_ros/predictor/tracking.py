"""Speed tracking: vibrometer samples -> detected cars and their speed estimates.

Pure numpy; wraps :class:`vbi_ros.analysis.speed_estimation.SpeedEstimator`.

:class:`CarDetector` (between runs) finds the start of a car's stream: the first *moving*
sample (status OK, speed in (``speed``, ``v_max``)) after at least ``quiet`` seconds without
one, confirmed when at least half the samples of the following ``window`` seconds are moving
(an isolated spike is not a car). A moving stream that was not preceded by a quiet period
(the predictor started while a car was rolling) is skipped: its position anchor is unknown.
Times are integer nanoseconds here (message stamps), so the detection instant is exact.

:class:`SpeedTracking` (during a run) feeds a run's samples, in run time, to one
``SpeedEstimator`` anchored at the detection instant with the car at ``x_acquire``. With
``case='separate'`` the estimator's new-car detection (a signal gap, or a steady level jump:
the vibrometer switched to the next car) starts the next car; the previous car keeps its last
estimate. Otherwise the stream never starts another car within a run (a signal gap is a
dropout: the estimate is extrapolated and resumes afterwards).
"""
from __future__ import annotations

import dataclasses
import math
from typing import List, Optional, Tuple

import numpy as np

from vbi_ros.analysis.speed_estimation import SpeedEstimate, SpeedEstimator, SpeedPrior
from vbi_ros.devices.source import Status

from .config import PredictorConfig

_OK = int(Status.OK)


class CarDetector:
    """Finds a car's stream start in the vibrometer samples (see the module docstring)."""

    def __init__(self, speed: float = 0.1, window: float = 0.05, quiet: float = 0.3,
                 v_max: float = 6.0, keep_s: float = 2.0) -> None:
        self.speed, self.v_max = float(speed), float(v_max)
        self.window_ns = int(round(window * 1e9))
        self.quiet_ns = int(round(quiet * 1e9))
        self.keep_ns = int(round(max(keep_s, 2 * window) * 1e9))
        self.skipped_streams = 0
        self.rejected_spikes = 0
        self.reset()

    def reset(self, keep_times: bool = False) -> None:
        """Forget the buffered samples; ``keep_times`` keeps when moving samples were last
        seen (after a run: its car must be quiet again before the next detection)."""
        self._t = np.zeros(0, dtype=np.int64)
        self._v = np.zeros(0)
        self._s = np.zeros(0, dtype=np.int64)
        if not keep_times:
            self.t_first: Optional[int] = None
            self.t_last_moving: Optional[int] = None
        self._candidate: Optional[int] = None
        self._scan_from: Optional[int] = None       # samples before this time are decided

    def moving(self, v: np.ndarray, st: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return (st == _OK) & np.isfinite(v) & (v > self.speed) & (v < self.v_max)

    def observe(self, t_ns: np.ndarray, v: np.ndarray, st: np.ndarray) -> None:
        """Only keep track of moving samples (during a run: no detection)."""
        if t_ns.size == 0:
            return
        if self.t_first is None:
            self.t_first = int(t_ns[0])
        mv = self.moving(v, st)
        if mv.any():
            self.t_last_moving = int(t_ns[mv][-1])

    def feed(self, t_ns: np.ndarray, v: np.ndarray, st: np.ndarray) -> Optional[int]:
        """Add samples (sorted times); returns the detected stream start (ns) or None.

        After a detection the samples from the start on are in :meth:`samples_from`."""
        if t_ns.size:
            if self.t_first is None:
                self.t_first = int(t_ns[0])
            self._t = np.concatenate((self._t, t_ns.astype(np.int64)))
            self._v = np.concatenate((self._v, v.astype(float)))
            self._s = np.concatenate((self._s, st.astype(np.int64)))
        if self._t.size == 0:
            return None
        found = self._scan()
        # keep a bounded history (and everything from a pending candidate on)
        t_keep = int(self._t[-1]) - self.keep_ns
        if self._candidate is not None:
            t_keep = min(t_keep, self._candidate)
        if self._t[0] < t_keep:
            k = int(np.searchsorted(self._t, t_keep))
            self._t, self._v, self._s = self._t[k:], self._v[k:], self._s[k:]
        return found

    def _scan(self) -> Optional[int]:
        t, mv = self._t, self.moving(self._v, self._s)
        t_new = int(t[-1])
        start = 0 if self._scan_from is None else int(np.searchsorted(t, self._scan_from))
        while True:
            if self._candidate is None:
                idx = np.flatnonzero(mv[start:]) + start
                if idx.size == 0:
                    self._scan_from = t_new + 1
                    return None
                prev = self.t_last_moving
                # first moving sample preceded by a quiet stretch
                tm = t[idx]
                before = np.concatenate(([prev if prev is not None else -(2 ** 62)], tm[:-1]))
                gaps = tm - before
                covered = tm - (self.t_first if self.t_first is not None else tm[0])
                ok = (gaps >= self.quiet_ns) & (covered >= self.quiet_ns)
                good = np.flatnonzero(ok)
                if good.size == 0:
                    self.t_last_moving = int(tm[-1])
                    if prev is None or int(tm[0]) - prev >= self.quiet_ns:
                        self.skipped_streams += 1      # a stream joined in progress
                    self._scan_from = t_new + 1
                    return None
                g = int(good[0])
                if g > 0:
                    self.t_last_moving = int(tm[g - 1])
                self._candidate = int(tm[g])
                start = int(idx[g])
            # confirm the candidate over its window
            c = self._candidate
            if t_new < c + self.window_ns:
                self._scan_from = c
                return None
            i0 = int(np.searchsorted(t, c))
            i1 = int(np.searchsorted(t, c + self.window_ns, side="right"))
            if np.count_nonzero(mv[i0:i1]) >= 0.5 * max(1, i1 - i0):
                self._candidate = None
                self.t_last_moving = int(t[mv][-1])
                self._scan_from = t_new + 1          # all buffered samples are decided
                return c
            self.rejected_spikes += 1            # not a car: keep the quiet timer
            self._candidate = None
            start = i0 + 1

    def samples_from(self, t_ns: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = int(np.searchsorted(self._t, t_ns))
        return self._t[k:], self._v[k:], self._s[k:]


@dataclasses.dataclass
class CarTrack:
    """One car of the stream (``train``: which train of the run it moves; -1: ignored)."""

    stream_index: int
    train: int
    t_start: float                    # run time of its stream start (the position anchor)
    estimate: Optional[SpeedEstimate] = None
    final: bool = False               # the stream moved on to the next car
    how: str = "detected"             # detected (after a quiet stretch) | gap | level_jump


class SpeedTracking:
    """The speed estimates of one run's cars (see the module docstring).

    New cars (``case='separate'``): a signal gap longer than ``speed.new_car_gap_s`` (the
    estimator's own rule: the next car starts at the first sample with signal), or a *level
    jump*: for ``level_hold`` s the OK samples sit, by their median, more than
    ``speed.level_jump_mps`` from the current car's fit, at a plausible moving speed (a car
    falling off the track after the plate, whose reading collapses, is not a new car). The next car then starts at the
    change point (the first sample from which the short-window median residual stays beyond
    half the jump), found in the raw samples, so its position anchor is the instant its
    stream began (the estimator's level-jump rule, which anchors at the first *clean* bin
    after the jump, is not used).
    """

    def __init__(self, cfg: PredictorConfig, n_trains: int, x_acquire: float,
                 sample_rate: float, level_hold: float = 0.3,
                 plate_length: float = math.inf) -> None:
        self.cfg = cfg
        self.plate_length = float(plate_length)
        self.n_trains = int(n_trains)
        self.separate = cfg.case == "separate"
        min_samples = cfg.min_samples or max(10, int(round(0.5 * cfg.min_span_s * sample_rate)))
        self.estimator = SpeedEstimator(
            x_acquire=x_acquire, x_acquire_std=cfg.x_acquire_std, gate_sigma=cfg.gate_sigma,
            min_samples=min_samples, min_span_s=cfg.min_span_s, max_gap_s=cfg.max_gap_s,
            max_extrapolation_s=cfg.max_extrapolation_s, prior=SpeedPrior(),
            new_car_gap_s=(cfg.new_car_gap_s if self.separate and cfg.new_car_gap_s > 0
                           else None),
            level_jump_mps=None)
        self.level_jump = cfg.level_jump_mps if self.separate and cfg.level_jump_mps > 0 \
            else None
        self.level_hold = float(level_hold)
        #: optional ``f(track, t) -> x``: the tracked point's position from the predictor's
        #: motion model (with its position fixes); default: the estimator's own anchor
        self.position_of = None
        self.v_moving = max(2.0 * cfg.detect_speed, 0.2)
        self.cars: List[CarTrack] = [CarTrack(0, 0, 0.0)]
        self.t_last = -math.inf
        self.samples = 0
        self._raw_t = np.zeros(0)
        self._raw_v = np.zeros(0)
        self._raw_s = np.zeros(0, dtype=np.int64)
        self._keep_s = 2.0

    @property
    def current(self) -> CarTrack:
        return self.cars[-1]

    def _new_track(self, k: int, t0: float) -> CarTrack:
        train = len(self.cars) if len(self.cars) < self.n_trains else -1
        track = CarTrack(k, train, float(t0))
        self.cars.append(track)
        return track

    def update(self, t: np.ndarray, v: np.ndarray, st: np.ndarray) -> List[CarTrack]:
        """Feed samples (run times); returns the cars that started in this block."""
        if t.size == 0:
            return []
        self.samples += int(t.size)
        self.t_last = max(self.t_last, float(t[-1]))
        if self.level_jump is not None:
            self._raw_t = np.concatenate((self._raw_t, t))
            self._raw_v = np.concatenate((self._raw_v, v))
            self._raw_s = np.concatenate((self._raw_s, st.astype(np.int64)))
            k = int(np.searchsorted(self._raw_t, self._raw_t[-1] - self._keep_s))
            if k:
                self._raw_t, self._raw_v, self._raw_s = (self._raw_t[k:], self._raw_v[k:],
                                                         self._raw_s[k:])
        before = self.estimator.car_index
        est = self.estimator.update(t, v, st)
        new: List[CarTrack] = []
        if self.estimator.car_index != before:
            new += self._close_current(before, est, float(t[0]), "gap")
        self.current.estimate = est
        if self.level_jump is not None:
            t_c = self._level_jump(est)
            if t_c is not None:
                k_before = self.estimator.car_index
                self.estimator.reset(t_c)
                m = self._raw_t >= t_c
                est = self.estimator.update(self._raw_t[m], self._raw_v[m], self._raw_s[m])
                new += self._close_current(k_before, est, t_c, "level_jump")
                self.current.estimate = est
        return new

    def _close_current(self, before: int, est: SpeedEstimate, t_fallback: float,
                       how: str) -> List[CarTrack]:
        prev = self.estimator.previous
        self.current.estimate = prev if prev is not None else self.current.estimate
        self.current.final = True
        new = []
        for k in range(before + 1, self.estimator.car_index + 1):
            last = k == self.estimator.car_index
            t0 = est.t_ref if (last and math.isfinite(est.t_ref)) else t_fallback
            track = self._new_track(k, t0)
            track.final = not last
            track.how = how
            new.append(track)
        return new

    def _level_jump(self, est: SpeedEstimate) -> Optional[float]:
        """The change point of a steady jump away from the current fit, or None."""
        if not (est.valid and math.isfinite(est.v0) and est.span_s >= 0.5):
            return None
        t, v, s = self._raw_t, self._raw_v, self._raw_s
        ok = (s == _OK) & np.isfinite(v) & (t >= est.t_ref)
        t, v = t[ok], v[ok]
        if t.size < 10 or t[-1] - t[0] < self.level_hold:
            return None
        win = t >= t[-1] - self.level_hold
        if np.count_nonzero(win) < 10:
            return None
        r = v - np.asarray(est.speed_at(t), dtype=float)
        med = float(np.median(r[win]))
        level = float(np.median(v[win]))
        jump = self.level_jump
        assert jump is not None
        if abs(med) < jump or level < self.v_moving:
            return None
        v_fit = float(est.speed_at(t[-1]))
        x_now = (self.position_of(self.current, float(t[-1])) if self.position_of is not None
                 else float(est.position_at(t[-1])))
        if level < 0.6 * v_fit and not (x_now <= self.plate_length - 0.1):
            return None                 # the car fell off the track after the plate
        if np.count_nonzero(np.abs(r[win]) > 0.5 * jump) < 0.7 * np.count_nonzero(win):
            return None
        # change point: the short-window median residual beyond half the jump (same sign)
        # from there to the end
        n = r.size
        h = 2
        med5 = np.array([np.median(r[max(0, i - h):min(n, i + h + 1)]) for i in range(n)])
        beyond = np.sign(med) * med5 > 0.5 * jump
        if not beyond[-1]:
            return None
        below = np.flatnonzero(~beyond)
        i0 = int(below[-1]) + 1 if below.size else 0
        return float(t[i0])

    def extrapolate(self, t_now: float) -> SpeedEstimate:
        """The current car's estimate evaluated at ``t_now`` (no new samples)."""
        est = self.estimator.estimate_at(t_now)
        self.current.estimate = est
        return est
