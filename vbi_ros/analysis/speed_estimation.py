"""Online, robust estimate of a model car's speed history from laser-vibrometer samples.

Pure numpy; no ROS and no message types: plain float arrays in, :class:`SpeedEstimate` out, so a
node (or a modal Kalman filter beside this) can wrap it.

Model
-----
The car coasts at constant acceleration (thesis section 5.2.4: "the speed of the car varies at an
almost constant deceleration", 0.04-0.08 m/s^2)::

    v(t) = v0 + a (t - t_ref)
    x(t) = x_at_ref + v0 (t - t_ref) + a (t - t_ref)^2 / 2          (until v reaches 0)

``x`` is the track position of the tracked point (the front axle), 0 at the start of the plate.
The position is anchored by the vibrometer geometry: the car is at ``x_acquire`` when its stream
starts (the first sample after construction or a reset; after an automatic new-car reset, the
first sample with signal after the gap). :meth:`SpeedEstimate.time_at_position` then gives, for
example, the instant the front axle reaches the plate (x = 0).

Pipeline (per :meth:`SpeedEstimator.update`)
--------------------------------------------
1. *Sample gates.* Non-finite times are dropped; samples whose status is not ``Status.OK`` or
   whose value is not finite or outside ``(v_min, v_max)`` (physical plausibility) are counted
   but not used.
2. *Bins and the median pre-gate.* Samples are grouped into bins of ``bin_s`` (10 ms) on a fixed
   time grid; the newest, possibly incomplete bin is held until it is complete. In each bin a
   sample further than ``pre_gate_sigma`` noise sigmas from the bin median is rejected (isolated
   spikes); the bin keeps the mean time and mean value of the rest, their count and the bin's
   robust spread (1.4826 * MAD). Per update this is O(block).
3. *Spread gate.* A bin whose spread exceeds ``spread_gate`` times the typical spread (median over
   the bins) is ringing (entry, exit, supports, falling off) and is not a candidate.
4. *Robust regression* on the candidate bins: Theil-Sen start (or the previous fit, whichever
   has the smaller median residual), then iteratively reweighted least squares with Huber
   weights and a hard residual gate at ``gate_sigma`` times the residual scale (MAD of the
   candidates first, then of the inliers). Bins within ``guard_s`` of an unusable bin (ringing,
   saturated, implausible) or of a residual beyond twice the gate are rejected as well: the
   decaying tail of a transient sinks below the noise but is not zero-mean over its length. A
   weak Gaussian prior on ``a`` (and optionally ``v0``) regularises short spans. The
   regression runs over the stored bins (at most ``max_bins``, a 10 ms bin each), so an update
   costs O(block + bins); a whole run is a few hundred bins. It is skipped when no bin with
   signal arrived (a held model stays exactly frozen).
5. *Covariance* of (v0, a): a sandwich estimate under a fitted model of the residual
   correlation, white noise plus an exponentially correlated part, gamma(lag) = nugget * [lag=0]
   + c * rho^lag, fitted by least squares to the autocovariance of the inlier-bin residuals
   (with a constant offset that absorbs the bias the fitted line puts on residual
   autocovariances; correlation time at most ``max_corr_time_s``), scaled for the few
   effectively independent residuals of a short run (Student-t variance with n_eff - 2 degrees
   of freedom). The slowly varying "local oscillation" of the speed the thesis mentions makes
   neighbouring bins correlated: ignoring that, or a Bartlett/Newey-West kernel (biased low on
   runs this short), gave 2-sigma coverage of only ~75-85 % in simulation. The variances are
   never below the independent-residual estimate nor below a delete-a-block jackknife over
   ``jackknife_blocks`` stretches of the run (model-free); combined with the prior as
   information.
6. *Physical plausibility of the fit*: ``|a| <= a_max`` and the fitted speed over the inlier span
   within ``(v_min, v_max)``; an implausible fit is not taken (the previous one is held).

Validity and signal loss
------------------------
``valid`` needs at least ``min_samples`` inlier samples spanning at least ``min_span_s`` and a
plausible fit, and no more than ``max_extrapolation_s`` of extrapolation. When no inlier has
arrived for more than ``max_gap_s`` the estimate is *extrapolated* from the last fit:
``extrapolating`` is True, ``note`` says why (no OK samples: the signal is lost; or OK samples all
rejected), (v0, a) stay frozen and the speed/position uncertainty grows with the time since the
last inlier as if the acceleration had changed by ``accel_uncertainty`` (1 sigma) at that instant:
var(v) += (sa g)^2, var(x) += (sa g^2 / 2)^2.

Several cars
------------
The vibrometer sees one car at a time; the next car's stream starts later. A new car is detected
(and the estimator resets itself, see :meth:`SpeedEstimator.reset`) when

* the sample clock jumps by more than 1e7 s (a new stream), or
* no sample with signal (status other than DROPOUT / NO_TARGET / LASER_OFF) has arrived for more
  than ``new_car_gap_s`` (default 1 s: longer than any focus loss during a run, shorter than the
  seconds between two cars' streams); the new car starts at the first sample with signal; or,
  only with ``level_jump_mps`` set,
* after an established fit (span >= 1 s), the clean (low-spread) bins of at least
  ``level_jump_hold_s`` are all rejected and sit consistently (residual MAD below a third of the
  jump) more than ``level_jump_mps`` away from the fit: the stream switched to another car with
  no gap. The new car starts at the first of those bins. Off by default: a car that falls off the
  track also leaves the line, though not at a steady level.

The previous car's last estimate stays available as :attr:`SpeedEstimator.previous`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import List, Optional, Tuple

import numpy as np
from scipy import fft as _fft

from vbi_ros.devices.source import Status

__all__ = [
    "SpeedPrior", "SpeedEstimate", "SpeedEstimator", "time_at_position", "SIGNAL_LOST_CODES",
]

#: status codes that mean "no target in the beam" (a gap between cars), as opposed to a present
#: but unusable signal (e.g. OUT_OF_RANGE while the car rings)
SIGNAL_LOST_CODES = frozenset({int(Status.DROPOUT), int(Status.NO_TARGET), int(Status.LASER_OFF)})

_OK = int(Status.OK)
_LOST = np.array(sorted(SIGNAL_LOST_CODES))
_MAX_REL_TIME = 1.0e7   # s; a time this far from the stream's first sample is taken as garbage


@dataclasses.dataclass(frozen=True)
class SpeedPrior:
    """Independent Gaussian priors on (v0, a); ``std = inf`` (or a NaN mean) means none.

    The default says only that the car coasts with a small acceleration (the thesis measured
    -0.04 ... -0.08 m/s^2): a ~ N(-0.06, 0.05^2). With a second or more of data its weight is
    negligible (the data determine a to ~1e-3 m/s^2).
    """

    a_mean: float = -0.06
    a_std: float = 0.05
    v0_mean: float = math.nan
    v0_std: float = math.inf

    def information(self) -> Tuple[np.ndarray, np.ndarray]:
        """(P^-1, P^-1 mu) of the prior, with zeros for absent terms."""
        info = np.zeros((2, 2))
        vec = np.zeros(2)
        for k, (mean, std) in enumerate(((self.v0_mean, self.v0_std), (self.a_mean, self.a_std))):
            if math.isfinite(mean) and math.isfinite(std) and std > 0.0:
                info[k, k] = 1.0 / (std * std)
                vec[k] = mean / (std * std)
        return info, vec


def time_at_position(x: float, *, t_ref: float, x_at_ref: float, v0: float, a: float
                     ) -> Optional[float]:
    """When ``x_at_ref + v0 tau + a tau^2 / 2`` reaches ``x`` while moving forward; None if never.

    Solves the quadratic in the cancellation-free form ``tau = 2 dx / (v0 + sqrt(v0^2 + 2 a dx))``
    (the root on which the speed ``sqrt(v0^2 + 2 a dx)`` is non-negative), which also holds for
    ``a = 0``. With ``a < 0`` the car stops at ``x_at_ref - v0^2 / (2 a)``: positions beyond are
    never reached (None). ``dx < 0`` gives a time before ``t_ref`` (None if the model would have
    the car moving backwards then).
    """
    vals = (x, t_ref, x_at_ref, v0, a)
    if not all(math.isfinite(float(q)) for q in vals):
        return None
    dx = float(x) - float(x_at_ref)
    if dx == 0.0:
        return float(t_ref)
    disc = v0 * v0 + 2.0 * a * dx
    if disc < 0.0:
        return None
    denom = v0 + math.sqrt(disc)
    if denom <= 0.0:
        return None
    tau = 2.0 * dx / denom
    return float(t_ref) + tau


@dataclasses.dataclass(frozen=True)
class SpeedEstimate:
    """The speed model of one car, evaluated at ``t_now``.

    ``cov`` is the 2x2 covariance of (v0, a) from the data (and prior). ``speed_std``,
    ``position_std`` and ``state_cov`` (covariance of (position, speed) at ``t_now``) include the
    position-anchor uncertainty and the extrapolation growth. ``inlier_fraction`` is inlier
    samples / all samples received for this car (any status). Unknown quantities are NaN.
    """

    t_ref: float
    v0: float
    a: float
    cov: np.ndarray
    speed_now: float
    position_now: float
    inlier_fraction: float
    n_used: int
    valid: bool
    extrapolating: bool
    note: str
    t_now: float = math.nan
    x_at_ref: float = math.nan
    speed_std: float = math.nan
    position_std: float = math.nan
    state_cov: np.ndarray = dataclasses.field(default_factory=lambda: np.full((2, 2), np.nan))
    n_received: int = 0
    span_s: float = 0.0
    residual_std: float = math.nan
    time_since_inlier: float = math.nan
    car_index: int = 0

    # -- model evaluation -------------------------------------------------------------------
    @property
    def t_stop(self) -> float:
        """When the model's speed reaches 0 (inf if it never does)."""
        if self.a < 0.0 and self.v0 > 0.0:
            return self.t_ref - self.v0 / self.a
        return math.inf

    def speed_at(self, t):
        """Model speed at time(s) ``t`` (0 after the car has stopped)."""
        tau = np.asarray(t, dtype=float) - self.t_ref
        v = self.v0 + self.a * tau
        if self.a < 0.0:
            v = np.where(tau > (self.t_stop - self.t_ref), 0.0, v)
        return float(v) if np.ndim(v) == 0 else v

    def position_at(self, t):
        """Model position at time(s) ``t`` (held after the car has stopped)."""
        tau = np.asarray(t, dtype=float) - self.t_ref
        if self.a < 0.0 and math.isfinite(self.t_stop):
            tau = np.minimum(tau, self.t_stop - self.t_ref)
        x = self.x_at_ref + self.v0 * tau + 0.5 * self.a * tau * tau
        return float(x) if np.ndim(x) == 0 else x

    def time_at_position(self, x: float) -> Optional[float]:
        """When the tracked point (front axle) reaches track position ``x``; None if never.

        E.g. ``time_at_position(0.0)``: the front axle reaches the plate.
        """
        return time_at_position(x, t_ref=self.t_ref, x_at_ref=self.x_at_ref, v0=self.v0,
                                a=self.a)

    def time_at_position_std(self, x: float) -> float:
        """1-sigma of :meth:`time_at_position` from ``cov`` (delta method; NaN if undefined).

        From F = v0 tau + a tau^2/2 - dx = 0: d tau/d v0 = -tau / v, d tau/d a = -tau^2 / (2 v).
        The position anchor's own uncertainty is not included.
        """
        t = self.time_at_position(x)
        if t is None:
            return math.nan
        tau = t - self.t_ref
        v = self.v0 + self.a * tau
        if v <= 0.0:
            return math.inf
        j = np.array([-tau / v, -tau * tau / (2.0 * v)])
        var = float(j @ self.cov @ j)
        return math.sqrt(var) if var >= 0.0 else math.nan

    def rebased(self, t_ref: float) -> "SpeedEstimate":
        """The same model expressed with another reference time (v0 becomes v(t_ref))."""
        d = float(t_ref) - self.t_ref
        jac = np.array([[1.0, d], [0.0, 1.0]])
        return dataclasses.replace(
            self, t_ref=float(t_ref), v0=self.v0 + self.a * d, cov=jac @ self.cov @ jac.T,
            x_at_ref=self.x_at_ref + self.v0 * d + 0.5 * self.a * d * d)


def _lag_sums(a: np.ndarray, b: np.ndarray, lmax: int) -> np.ndarray:
    """``sum_i a[i] b[i + l]`` for l = 0 .. lmax (zero-padded FFT correlation)."""
    n = a.size
    lmax = int(min(max(lmax, 0), max(n - 1, 0)))
    nfft = _fft.next_fast_len(n + lmax + 1, real=True)
    out = _fft.irfft(np.conj(_fft.rfft(a, nfft)) * _fft.rfft(b, nfft), nfft)[:lmax + 1]
    if out.size < lmax + 1:
        out = np.concatenate((out, np.zeros(lmax + 1 - out.size)))
    return out


def _row_median(vals: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Median of each row's first ``k`` non-NaN values (NaN-padded rows; NaN where k = 0)."""
    srt = np.sort(vals, axis=1)            # NaN sort last
    r = np.arange(vals.shape[0])
    lo = np.clip((k - 1) // 2, 0, vals.shape[1] - 1)
    hi = np.clip(k // 2, 0, vals.shape[1] - 1)
    med = 0.5 * (srt[r, lo] + srt[r, hi])
    return np.where(k > 0, med, np.nan)


def _near(x: np.ndarray, marks: np.ndarray, dist: float) -> np.ndarray:
    """For each x: is a (sorted) mark other than x itself within ``dist`` of it?"""
    if marks.size == 0:
        return np.zeros(x.shape, dtype=bool)
    lo = np.searchsorted(marks, x, side="left")     # marks[lo - 1] < x
    hi = np.searchsorted(marks, x, side="right")    # marks[hi] > x
    dl = np.where(lo > 0, x - marks[np.maximum(lo - 1, 0)], np.inf)
    dr = np.where(hi < marks.size, marks[np.minimum(hi, marks.size - 1)] - x, np.inf)
    return np.minimum(dl, dr) <= dist


class SpeedEstimator:
    """Robust online fit of ``v = v0 + a (t - t_ref)`` to vibrometer samples of one car at a time.

    Parameters (SI units):
        t_ref: reference time of v0 for the first car (None: the time of its first sample).
        x_acquire: track position of the front axle when a car's stream starts (the vibrometer
            geometry; 0 = start of the plate); ``x_acquire_std`` its 1-sigma.
        gate_sigma: hard residual gate, in residual-scale units (bins).
        pre_gate_sigma: in-bin median pre-gate, in noise sigmas (samples).
        spread_gate: a bin whose spread exceeds this times the typical spread is not used.
        guard_s: bins this close to an unusable bin (ringing, saturated, implausible, or a
            residual beyond twice the gate) are rejected too (decaying ringing, bump edges).
        min_samples, min_span_s: inlier samples and inlier time span needed for ``valid``.
        max_gap_s: no inlier for longer than this -> extrapolating (default 0.25 s: the
            rejected stretch over a support at low speed is ~0.2 s).
        max_extrapolation_s: beyond this much extrapolation the estimate is no longer ``valid``.
        accel_uncertainty: 1-sigma acceleration change assumed for the extrapolation growth.
        prior: :class:`SpeedPrior` (None: no prior).
        v_min, v_max, a_max: physical plausibility bounds.
        bin_s: bin width; max_corr_time_s: longest residual correlation time the covariance
            allows for.
        new_car_gap_s: a signal gap longer than this starts a new car (None: never).
        level_jump_mps, level_jump_hold_s: the level-jump new-car rule (None: off).
        jackknife_blocks: blocks of the delete-a-block jackknife floor on the variances
            (< 4: off).
        max_bins: bins kept per car (the oldest are dropped beyond; a sliding window).
    """

    def __init__(self, t_ref: Optional[float] = None, *, x_acquire: float = 0.0,
                 x_acquire_std: float = 0.0, gate_sigma: float = 3.5,
                 pre_gate_sigma: float = 4.0, spread_gate: float = 3.0, guard_s: float = 0.05,
                 jackknife_blocks: int = 8,
                 min_samples: int = 200, min_span_s: float = 0.5, max_gap_s: float = 0.25,
                 max_extrapolation_s: float = 3.0, accel_uncertainty: float = 0.05,
                 prior: Optional[SpeedPrior] = SpeedPrior(), v_min: float = 0.02,
                 v_max: float = 6.0, a_max: float = 1.0, bin_s: float = 0.01,
                 max_corr_time_s: float = 0.3, new_car_gap_s: Optional[float] = 1.0,
                 level_jump_mps: Optional[float] = None, level_jump_hold_s: float = 0.3,
                 max_bins: int = 12000) -> None:
        if not (bin_s > 0.0 and gate_sigma > 0.0 and max_gap_s >= 0.0 and v_max > v_min):
            raise ValueError("SpeedEstimator: need bin_s > 0, gate_sigma > 0, max_gap_s >= 0, "
                             "v_max > v_min")
        self.x_acquire = float(x_acquire)
        self.x_acquire_std = float(x_acquire_std)
        self.gate_sigma = float(gate_sigma)
        self.pre_gate_sigma = float(pre_gate_sigma)
        self.spread_gate = float(spread_gate)
        self.guard_s = float(guard_s)
        self.jackknife_blocks = int(jackknife_blocks)
        self.min_samples = int(min_samples)
        self.min_span_s = float(min_span_s)
        self.max_gap_s = float(max_gap_s)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.accel_uncertainty = float(accel_uncertainty)
        self.prior = prior
        self.v_min = float(v_min)
        self.v_max = float(v_max)
        self.a_max = float(a_max)
        self.bin_s = float(bin_s)
        self.max_corr_time_s = float(max_corr_time_s)
        self.new_car_gap_s = None if new_car_gap_s is None else float(new_car_gap_s)
        self.level_jump_mps = None if level_jump_mps is None else float(level_jump_mps)
        self.level_jump_hold_s = float(level_jump_hold_s)
        self.max_bins = max(16, int(max_bins))
        if prior is None:
            self._prior_info, self._prior_vec = np.zeros((2, 2)), np.zeros(2)
        else:
            self._prior_info, self._prior_vec = prior.information()
        self._origin: Optional[float] = None   # time origin of the internal relative times
        self._dt: float = math.nan              # sample period seen
        self.previous: Optional[SpeedEstimate] = None
        self.car_index = 0
        self._events: List[str] = []
        self._new_car(t_ref=t_ref, t_start=None)

    # -- public API -------------------------------------------------------------------------
    def reset(self, t: Optional[float] = None, *, t_ref: Optional[float] = None,
              x_acquire: Optional[float] = None) -> None:
        """Start a new car: forget the fit and the bins; keep the last estimate in ``previous``.

        ``t`` is when the new car's stream starts (its position anchor; None: its first
        sample); samples earlier than ``t`` arriving later are ignored. ``t_ref`` defaults to
        the anchor; ``x_acquire`` overrides the geometry for this car.
        """
        if self._pending is not None:
            pt, pv, ps = self._pending
            self._pending = None
            self._close_bins(pt, pv, ps)
            self._refit()
        self.previous = self._estimate(self._t_last if self._t_last is not None else math.nan)
        self.car_index += 1
        if x_acquire is not None:
            self.x_acquire = float(x_acquire)
        self._new_car(t_ref=t_ref, t_start=None if t is None else float(t))
        self._events.append(f"new car #{self.car_index}" + ("" if t is None else f" at t={t:.3f}"))

    def update(self, t, v, status=None) -> SpeedEstimate:
        """Add a block of samples (times ``t`` in s, speeds ``v`` in m/s, optional status codes
        with ``Status.OK`` = 0; None: OK where ``v`` is finite) and return the estimate at the
        newest sample time. Never raises on finite/NaN/inf values or odd times; raises
        ValueError only if the arrays' lengths differ."""
        t = np.asarray(t, dtype=float).ravel()
        v = np.asarray(v, dtype=float).ravel()
        if status is None:
            st = np.where(np.isfinite(v), _OK, int(Status.DROPOUT)).astype(np.int64)
        else:
            raw = np.asarray(status).ravel()
            if raw.dtype.kind not in "iub":   # floats, objects: non-finite -> DROPOUT
                with np.errstate(all="ignore"):
                    raw = np.asarray(raw, dtype=float)
                    raw = np.where(np.isfinite(raw) & (np.abs(raw) < 2 ** 31), raw,
                                   int(Status.DROPOUT))
            st = raw.astype(np.int64, copy=False)
        if not (t.shape == v.shape == st.shape):
            raise ValueError(f"SpeedEstimator.update: t {t.shape}, v {v.shape} and status "
                             f"{st.shape} must have the same length")
        with np.errstate(all="ignore"):
            self._update(t, v, st)
        t_eval = self._t_last if self._t_last is not None else math.nan
        est = self._estimate(t_eval)
        self._events.clear()
        return est

    def estimate_at(self, t: float) -> SpeedEstimate:
        """The current model evaluated at time ``t`` (extrapolated with growing uncertainty when
        ``t`` is more than ``max_gap_s`` after the last inlier)."""
        with np.errstate(all="ignore"):
            return self._estimate(float(t))

    def flush(self) -> SpeedEstimate:
        """Close the held (newest, possibly incomplete) bin and refit; e.g. at the end of a
        stream."""
        with np.errstate(all="ignore"):
            if self._pending is not None:
                pt, pv, ps = self._pending
                self._pending = None
                self._close_bins(pt, pv, ps)
                self._refit()
        return self._estimate(self._t_last if self._t_last is not None else math.nan)

    def bins(self) -> dict:
        """The stored bins as arrays (absolute mean time, mean value, samples used / OK / all,
        spread, inlier weight): for diagnostics and plots."""
        o = self._origin if self._origin is not None else 0.0
        n = self._nb
        return {"t": self._bt[:n] + o, "v": self._bv[:n].copy(), "n_used": self._bnu[:n].copy(),
                "n_ok": self._bnok[:n].copy(), "n_total": self._bnt[:n].copy(),
                "spread": self._bsp[:n].copy(), "weight": self._bw[:n].copy()}

    # -- state ------------------------------------------------------------------------------
    def _new_car(self, t_ref: Optional[float], t_start: Optional[float]) -> None:
        self._t_ref_user = t_ref
        self._t_start = t_start           # anchor time (None: first sample)
        self._t_min_accept = t_start
        self._t_last: Optional[float] = None
        self._t_last_ok: Optional[float] = None
        self._t_last_present: Optional[float] = None
        self._last_closed = -(2 ** 62)
        self._pending: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = None
        cap = 64
        self._nb = 0
        self._bidx = np.zeros(cap, dtype=np.int64)
        self._bt = np.zeros(cap)       # mean time of the used samples (relative to origin)
        self._bv = np.zeros(cap)       # mean value of the used samples
        self._bnu = np.zeros(cap)      # used samples
        self._bnok = np.zeros(cap)     # OK samples
        self._bnt = np.zeros(cap)      # all samples
        self._bsp = np.full(cap, np.nan)   # robust spread of the plausible OK samples
        self._btl = np.zeros(cap)      # time of the last used sample
        self._bw = np.zeros(cap)       # final regression weight (0: rejected)
        self._bnp = np.zeros(cap)      # samples with signal (status not in SIGNAL_LOST_CODES)
        self._beta: Optional[np.ndarray] = None
        self._cov = np.full((2, 2), np.nan)
        self._scale = math.nan
        self._plausible = False
        self._implausible_note = ""
        self._t_last_inlier: Optional[float] = None
        self._n_used = 0
        self._span = 0.0
        self._dirty = False

    @property
    def t_ref(self) -> Optional[float]:
        """The reference time of v0 for the current car (None before its first sample)."""
        if self._t_ref_user is not None:
            return float(self._t_ref_user)
        return self._t_start

    # -- ingestion --------------------------------------------------------------------------
    def _update(self, t, v, st) -> None:
        keep = np.isfinite(t)
        if self._origin is None and keep.any():
            self._origin = float(t[keep][0])
        if self._origin is None:
            return
        near = np.abs(t - self._origin) < _MAX_REL_TIME
        if keep.any() and not (keep & near).any():
            # every time is far from the stream's clock: the clock jumped (or the first time
            # seen was garbage): restart on the new clock
            if self._nb or self._pending is not None:
                self.reset()
            self._origin = float(t[keep][0])
            near = np.abs(t - self._origin) < _MAX_REL_TIME
        keep &= near
        if not keep.all():
            t, v, st = t[keep], v[keep], st[keep]
        if t.size == 0:
            return
        order = np.argsort(t, kind="stable")
        t, v, st = t[order], v[order], st[order]
        if t.size > 1:
            d = np.diff(t)
            d = d[d > 0]
            if d.size:
                self._dt = float(np.median(d))
        # split at new-car gaps
        while t.size:
            cut = self._find_new_car(t, st)
            if cut is None:
                self._ingest(t, v, st)
                break
            if cut > 0:
                self._ingest(t[:cut], v[:cut], st[:cut])
                self._refit()
            self.reset(float(t[cut]))
            t, v, st = t[cut:], v[cut:], st[cut:]
            # the gap rule cannot fire again on the first sample of the new car
            self._t_last_present = float(t[0])
        self._refit()
        self._check_level_jump()

    def _find_new_car(self, t, st) -> Optional[int]:
        if self.new_car_gap_s is None:
            return None
        present = ~np.isin(st, _LOST)
        idx = np.flatnonzero(present)
        if idx.size == 0:
            return None
        tp = t[idx]
        prev = np.concatenate(([self._t_last_present if self._t_last_present is not None
                                else tp[0]], tp[:-1]))
        gaps = np.flatnonzero(tp - prev > self.new_car_gap_s)
        if gaps.size == 0:
            return None
        return int(idx[gaps[0]])

    def _ingest(self, t, v, st) -> None:
        if self._t_min_accept is not None:
            m = t >= self._t_min_accept
            t, v, st = t[m], v[m], st[m]
            if t.size == 0:
                return
        if self._t_start is None:
            self._t_start = float(t[0])
        self._t_last = float(t[-1]) if self._t_last is None else max(self._t_last, float(t[-1]))
        ok = st == _OK
        if ok.any():
            tl = float(t[ok][-1])
            self._t_last_ok = tl if self._t_last_ok is None else max(self._t_last_ok, tl)
        present = ~np.isin(st, _LOST)
        if present.any():
            tl = float(t[present][-1])
            self._t_last_present = (tl if self._t_last_present is None
                                    else max(self._t_last_present, tl))
        if self._pending is not None:
            pt, pv, ps = self._pending
            self._pending = None
            t = np.concatenate((pt, t))
            v = np.concatenate((pv, v))
            st = np.concatenate((ps, st))
            order = np.argsort(t, kind="stable")
            t, v, st = t[order], v[order], st[order]
        tr = t - self._origin
        idx = np.floor(tr / self.bin_s).astype(np.int64)
        late = idx <= self._last_closed
        if late.any():
            t, v, st, idx = t[~late], v[~late], st[~late], idx[~late]
            if t.size == 0:
                return
        last = idx[-1]
        complete = (math.isfinite(self._dt)
                    and (t[-1] - self._origin) + 0.5 * self._dt >= (last + 1) * self.bin_s)
        if not complete:
            hold = idx == last
            self._pending = (t[hold], v[hold], st[hold])
            t, v, st = t[~hold], v[~hold], st[~hold]
        if t.size:
            self._close_bins(t, v, st)

    def _noise_sigma(self) -> float:
        n = self._nb
        sp = self._bsp[:n]
        good = np.isfinite(sp) & (self._bnok[:n] >= 5)
        if good.any():
            return max(float(np.median(sp[good])), 1e-6)
        return math.nan

    _COLUMNS = ("_bidx", "_bt", "_bv", "_bnu", "_bnok", "_bnt", "_bsp", "_btl", "_bnp")

    def _close_bins(self, t, v, st) -> None:
        """Summarise complete bins (vectorised: a padded (bins x samples) table)."""
        tr = t - self._origin
        idx = np.floor(tr / self.bin_s).astype(np.int64)
        starts = np.concatenate(([0], np.flatnonzero(np.diff(idx)) + 1))
        counts = np.diff(np.concatenate((starts, [idx.size])))
        nb, width = starts.size, int(counts.max())
        row = np.repeat(np.arange(nb), counts)
        col = np.arange(idx.size) - np.repeat(starts, counts)
        ok = (st == _OK) & np.isfinite(v)
        use = ok & (v > self.v_min) & (v < self.v_max)
        vals = np.full((nb, width), np.nan)
        vals[row[use], col[use]] = v[use]
        k = use.astype(np.int64)
        k = np.bincount(row, weights=k, minlength=nb).astype(np.int64)
        med = _row_median(vals, k)
        dev = np.abs(vals - med[:, None])
        spread = 1.4826 * _row_median(dev, k)
        spread = np.where(k >= 3, spread, np.nan)
        sigma_hist = self._noise_sigma()
        sig = (np.full(nb, sigma_hist) if math.isfinite(sigma_hist)
               else np.where(np.isfinite(spread), spread, 0.0))
        thresh = self.pre_gate_sigma * np.maximum(sig, 1e-6)
        gated = (k >= 3)[:, None] & (dev > thresh[:, None])
        keep = use & ~gated[row, col]
        n_used = np.bincount(row, weights=keep, minlength=nb)
        sum_t = np.bincount(row, weights=np.where(keep, tr, 0.0), minlength=nb)
        sum_v = np.bincount(row, weights=np.where(keep, v, 0.0), minlength=nb)
        all_t = np.bincount(row, weights=tr, minlength=nb)
        last_t = np.full(nb, -np.inf)
        np.maximum.at(last_t, row[keep], tr[keep])
        last_any = tr[np.concatenate((starts[1:], [idx.size])) - 1]
        with np.errstate(all="ignore"):
            mean_t = np.where(n_used > 0, sum_t / np.maximum(n_used, 1), all_t / counts)
            mean_v = np.where(n_used > 0, sum_v / np.maximum(n_used, 1), np.nan)
        cols = {
            "_bidx": idx[starts], "_bt": mean_t, "_bv": mean_v, "_bnu": n_used,
            "_bnok": np.bincount(row, weights=ok, minlength=nb),
            "_bnt": counts.astype(float), "_bsp": spread,
            "_btl": np.where(n_used > 0, last_t, last_any),
            "_bnp": np.bincount(row, weights=~np.isin(st, _LOST), minlength=nb),
        }
        self._last_closed = max(self._last_closed, int(idx[-1]))
        self._append_columns(cols)

    def _append_columns(self, cols) -> None:
        k = int(np.asarray(cols["_bidx"]).size)
        if k == 0:
            return
        names = self._COLUMNS + ("_bw",)
        need = self._nb + k
        if need > self._bt.size:
            cap = max(need, 2 * self._bt.size)
            for name in names:
                old = getattr(self, name)
                new = np.zeros(cap, dtype=old.dtype)
                new[:self._nb] = old[:self._nb]
                setattr(self, name, new)
        sl = slice(self._nb, need)
        for name in self._COLUMNS:
            getattr(self, name)[sl] = cols[name]
        self._bw[sl] = 0.0
        self._nb = need
        # bins with only lost-signal samples change nothing in the fit
        if np.any(np.asarray(cols["_bnu"]) > 0) or np.any(np.asarray(cols["_bnp"]) > 0):
            self._dirty = True
        if self._nb > self.max_bins:  # sliding window
            drop = self._nb - self.max_bins
            for name in names:
                arr = getattr(self, name)
                arr[:self.max_bins] = arr[drop:self._nb]
            self._nb = self.max_bins
            self._dirty = True

    # -- regression -------------------------------------------------------------------------
    def _solve(self, x, y, w, s):
        s2 = s * s
        info = np.array([[w.sum(), (w * x).sum()], [(w * x).sum(), (w * x * x).sum()]]) / s2
        rhs = np.array([(w * y).sum(), (w * x * y).sum()]) / s2
        info = info + self._prior_info
        rhs = rhs + self._prior_vec
        try:
            beta = np.linalg.solve(info, rhs)
        except np.linalg.LinAlgError:
            return None
        return beta if np.all(np.isfinite(beta)) else None

    @staticmethod
    def _theil_sen(x, y) -> Optional[np.ndarray]:
        m = x.size
        if m < 2:
            return None
        if m > 120:
            sel = np.unique(np.linspace(0, m - 1, 120).round().astype(int))
            x, y = x[sel], y[sel]
        i, j = np.triu_indices(x.size, 1)
        dx = x[j] - x[i]
        ok = dx > 1e-9
        if not ok.any():
            return None
        slope = float(np.median((y[j][ok] - y[i][ok]) / dx[ok]))
        return np.array([float(np.median(y - slope * x)), slope])

    def _refit(self) -> None:
        """Refit over the stored bins; a no-op when no bin was added since the last fit (so a
        model held through a signal loss stays exactly frozen)."""
        if not self._dirty:
            return
        self._dirty = False
        n = self._nb
        t_ref = self.t_ref
        if n == 0 or t_ref is None:
            return
        x_all = self._bt[:n] - (t_ref - self._origin)
        y_all = self._bv[:n]
        nu = self._bnu[:n]
        sigma = self._noise_sigma()
        cand = (nu > 0) & np.isfinite(y_all)
        if math.isfinite(sigma):
            noisy = (self._bsp[:n] > self.spread_gate * sigma) & (self._bnok[:n] >= 5)
            cand &= ~noisy
        ci = np.flatnonzero(cand)
        if ci.size == 0:
            self._n_used = 0
            return
        x, y = x_all[ci], y_all[ci]
        # bins with signal that cannot be used (ringing, saturated, implausible): their
        # neighbours within guard_s are suspect too (decaying ringing, edges of a bump)
        bad_fixed = np.sort(x_all[(self._bnp[:n] > 0) & ~cand])
        nw = nu[ci] / max(float(np.median(nu[ci])), 1.0)
        nw = np.minimum(nw, 1.0)   # a full bin counts 1 (correlated noise: more samples no better)

        starts = []
        ts = self._theil_sen(x, y)
        if ts is not None:
            starts.append(ts)
        if self._beta is not None:
            starts.append(self._beta.copy())
        if not starts:  # a single time: flat line through the median at the prior's slope
            a0 = self.prior.a_mean if self.prior is not None and math.isfinite(
                self.prior.a_mean) else 0.0
            starts.append(np.array([float(np.median(y - a0 * x)), a0]))
        beta = min(starts, key=lambda b: float(np.median(np.abs(y - b[0] - b[1] * x))))

        s_floor = 1e-6
        w = nw.copy()
        inl = np.ones(x.size, dtype=bool)
        for it in range(25):
            r = y - beta[0] - beta[1] * x
            if it < 3 or inl.sum() < 3:
                s = 1.4826 * float(np.median(np.abs(r)))
            else:
                s = 1.4826 * float(np.median(np.abs(r[inl])))
            s = max(s, s_floor)
            u = np.abs(r) / s
            inl_new = u <= self.gate_sigma
            if self.guard_s > 0.0:
                bad_t = np.union1d(bad_fixed, x[u > 2.0 * self.gate_sigma])
                inl_new &= ~_near(x, bad_t, self.guard_s)
            hub = np.where(u <= 1.345, 1.0, 1.345 / np.maximum(u, 1e-12))
            w = nw * hub * inl_new
            if w.sum() <= 0.0:
                break
            nb = self._solve(x, y, w, s)
            if nb is None:
                break
            # converged: same inliers and a change far below any uncertainty (~1e-3)
            done = (np.array_equal(inl_new, inl) and abs(nb[0] - beta[0]) < 1e-6
                    and abs(nb[1] - beta[1]) < 1e-6)
            beta, inl = nb, inl_new
            if done and it >= 3:
                break

        r = y - beta[0] - beta[1] * x
        wi = w > 0
        if wi.sum() == 0:
            self._n_used = 0
            return
        cov, beta = self._covariance(x, y, w, r, beta, self._bidx[:n][ci])
        x_in = x[wi]
        span = float(x_in.max() - x_in.min())
        lo, hi = beta[0] + beta[1] * x_in.min(), beta[0] + beta[1] * x_in.max()
        plausible = (abs(beta[1]) <= self.a_max and self.v_min < min(lo, hi)
                     and max(lo, hi) < self.v_max and np.all(np.isfinite(cov)))
        if not plausible and self._plausible and self._beta is not None:
            self._implausible_note = (f"fit implausible (a={beta[1]:.3g} m/s^2, speed "
                                      f"{min(lo, hi):.3g}..{max(lo, hi):.3g} m/s); holding the "
                                      "previous fit")
            return
        self._implausible_note = "" if plausible else (
            f"fit implausible (a={beta[1]:.3g} m/s^2, speed {min(lo, hi):.3g}.."
            f"{max(lo, hi):.3g} m/s)")
        self._plausible = bool(plausible)
        self._beta = beta
        self._cov = cov
        self._scale = float(math.sqrt(max((w[wi] * r[wi] ** 2).sum() / max(w[wi].sum(), 1e-12),
                                          0.0)))
        self._bw[:n] = 0.0
        self._bw[ci] = w
        self._n_used = int(nu[ci][wi].sum())
        self._span = span
        self._t_last_inlier = float(self._btl[ci][wi].max()) + self._origin

    def _residual_correlation(self, idx: np.ndarray, r: np.ndarray) -> Tuple[float, float, float]:
        """Fit gamma(l) = nugget [l=0] + c rho^l (l in bins) to the residual autocovariance.

        ``idx`` are the (sorted) bin indices of the residuals ``r``; missing bins are gaps.
        Returns (nugget, c, rho); rho = 0 when no correlation is seen.
        """
        m = r.size
        g0 = float(np.mean(r * r))
        if m < 8 or g0 <= 0.0:
            return g0, 0.0, 0.0
        lmax = int(min(max(3, round(self.max_corr_time_s / self.bin_s)), m // 2))
        span = int(idx[-1] - idx[0]) + 1
        if span > 50 * m + 1000:  # very sparse (time jumps): look at the newest bins only
            keep = idx >= idx[-1] - (50 * m + 999)
            idx, r = idx[keep], r[keep]
            span = int(idx[-1] - idx[0]) + 1
        dense = np.zeros(span)
        have = np.zeros(span)
        dense[idx - idx[0]] = r
        have[idx - idx[0]] = 1.0
        cnt = np.rint(_lag_sums(have, have, lmax)[1:])
        gam = _lag_sums(dense, dense, lmax)[1:] / np.maximum(cnt, 1.0)
        use = cnt >= 5
        if use.sum() < 3:
            return g0, 0.0, 0.0
        lags = np.arange(1, lmax + 1, dtype=float)[use]
        gam = gam[use]
        # Least squares gamma(l) ~ c rho^l + b over all lags (not only a positive prefix: a tone,
        # such as the plate's first frequency, makes the autocovariance oscillate). The constant
        # b <= 0 absorbs the bias of residual autocovariances: the fitted line has taken out
        # part of the slow noise, lowering every lag by about the same amount. For each rho on a
        # grid of correlation times (c >= 0, b <= 0) is solved in closed form.
        taus = np.geomspace(self.bin_s, max(self.max_corr_time_s, 2.0 * self.bin_s), 48)
        rhos = np.exp(-self.bin_s / taus)
        basis = rhos[:, None] ** lags[None, :]                    # (grid, lags)
        k_l = float(lags.size)
        sb = basis.sum(axis=1)
        sbb = (basis * basis).sum(axis=1)
        sbg = basis @ gam
        sg = float(gam.sum())
        det = sbb * k_l - sb * sb
        with np.errstate(all="ignore"):
            cs = np.where(det > 1e-300, (k_l * sbg - sb * sg) / det, 0.0)
            bs = np.where(det > 1e-300, (sbb * sg - sb * sbg) / det, 0.0)
            # constraint b <= 0: else c alone
            c_only = np.clip(sbg / np.maximum(sbb, 1e-300), 0.0, None)
        pos_b = bs > 0.0
        cs = np.where(pos_b, c_only, cs)
        bs = np.where(pos_b, 0.0, bs)
        neg_c = cs < 0.0   # no decaying part: the constant alone
        cs = np.where(neg_c, 0.0, cs)
        bs = np.where(neg_c, min(sg / k_l, 0.0), bs)
        sse = ((gam[None, :] - cs[:, None] * basis - bs[:, None]) ** 2).sum(axis=1)
        k = int(np.argmin(sse))
        c, rho, b0 = float(cs[k]), float(rhos[k]), float(bs[k])
        if not (math.isfinite(c) and math.isfinite(b0)) or c <= 0.0:
            return g0, 0.0, 0.0
        c = min(c, g0 - b0)
        return max(g0 - b0 - c, 0.0), c, rho

    @staticmethod
    def _block_jackknife(XW, X, y, groups: int) -> np.ndarray:
        """Delete-a-block jackknife covariance of the WLS fit over ``groups`` contiguous blocks:
        a model-free check that catches residual structure the correlation model misses (e.g.
        the decaying tail of a transient that passed the gates)."""
        m = y.size
        edges = np.linspace(0, m, groups + 1).round().astype(int)
        A_tot = XW.T @ X
        b_tot = XW.T @ y
        betas = []
        for g0, g1 in zip(edges[:-1], edges[1:]):
            A = A_tot - XW[g0:g1].T @ X[g0:g1]
            b = b_tot - XW[g0:g1].T @ y[g0:g1]
            try:
                betas.append(np.linalg.solve(A, b))
            except np.linalg.LinAlgError:
                return np.full((2, 2), np.nan)
        B = np.array(betas)
        d = B - B.mean(axis=0)
        return (groups - 1.0) / groups * (d.T @ d)

    def _covariance(self, x, y, w, r, beta, idx) -> Tuple[np.ndarray, np.ndarray]:
        """Sandwich covariance under the fitted residual-correlation model (module docstring),
        floored at the independent-residual covariance, combined with the prior."""
        wi = w > 0
        xi, yi, wv, ri, ii = x[wi], y[wi], w[wi], r[wi], idx[wi]
        m = xi.size
        big = np.full((2, 2), np.nan)
        if m < 3 or float(xi.max() - xi.min()) < 2.0 * self.bin_s:
            # too little spread in time for a slope: the prior carries a
            sig = self._noise_sigma()
            sd = max(sig if math.isfinite(sig) else 0.0, 1e-3)
            info = np.array([[wv.sum(), (wv * xi).sum()], [(wv * xi).sum(), (wv * xi * xi).sum()]])
            info = info / (sd * sd) + self._prior_info
            try:
                cov = np.linalg.inv(info)
            except np.linalg.LinAlgError:
                return big, beta
            return cov, beta
        order = np.argsort(ii, kind="stable")
        xi, yi, wv, ii = xi[order], yi[order], wv[order], ii[order]
        X = np.column_stack((np.ones(m), xi))
        XW = X * wv[:, None]
        try:
            bread = np.linalg.inv(XW.T @ X)
        except np.linalg.LinAlgError:
            return big, beta
        beta_d = bread @ (XW.T @ yi)
        rd = yi - X @ beta_d
        s2 = float((wv * rd * rd).sum()) / max(wv.sum() - 2.0, 1.0)
        cov_iid = s2 * bread
        nugget, c, rho = self._residual_correlation(ii, rd)
        meat = (nugget + c) * (XW.T @ XW)
        span = int(ii[-1] - ii[0]) + 1
        if c > 0.0 and rho > 0.0 and span <= 50 * m + 1000:
            lag_max = min(int(math.ceil(math.log(1e-3) / math.log(rho))), span - 1)
            du = np.zeros(span)
            dq = np.zeros(span)
            du[ii - ii[0]] = XW[:, 0]
            dq[ii - ii[0]] = XW[:, 1]
            kern = c * rho ** np.arange(1, lag_max + 1, dtype=float)
            s_uu = _lag_sums(du, du, lag_max)[1:]
            s_qq = _lag_sums(dq, dq, lag_max)[1:]
            s_uq = _lag_sums(du, dq, lag_max)[1:] + _lag_sums(dq, du, lag_max)[1:]
            meat += np.array([[2.0 * kern @ s_uu, kern @ s_uq], [kern @ s_uq, 2.0 * kern @ s_qq]])
        elif c > 0.0 and rho > 0.0:  # very sparse in time: pairwise over sorted neighbours
            lag_max = int(math.ceil(math.log(1e-3) / math.log(rho)))
            for k in range(1, m):
                dl = ii[k:] - ii[:-k]
                near = dl <= lag_max
                if not near.any():
                    break
                kern = np.where(near, c * rho ** np.minimum(dl, lag_max), 0.0)
                cross = (XW[k:] * kern[:, None]).T @ XW[:-k]
                meat += cross + cross.T
        # Few effectively independent residuals (n_eff): the fitted line has absorbed two of
        # them, so the residual (co)variances are biased low by ~(n_eff - 2) / n_eff; and the
        # variance estimate is itself uncertain, so scale to the variance of a Student-t with
        # n_eff - 2 degrees of freedom.
        g0 = nugget + c
        n_eff = m / (1.0 + 2.0 * (c / g0) * rho / (1.0 - rho)) if g0 > 0.0 and c > 0.0 else m
        nu = n_eff - 2.0
        small = (n_eff / nu) * (nu / (nu - 2.0)) if nu > 3.0 else 5.0
        cov_model = min(small, 5.0) * (bread @ meat @ bread)
        d_mod = np.diag(cov_model)
        d_iid = np.diag(cov_iid)
        if self.jackknife_blocks >= 4 and m >= 4 * self.jackknife_blocks:
            d_jk = np.diag(self._block_jackknife(XW, X, yi, self.jackknife_blocks))
            if np.all(np.isfinite(d_jk)):
                d_iid = np.maximum(d_iid, d_jk)
        if not (np.all(np.isfinite(d_mod)) and np.all(d_mod > 0)):
            cov_d = cov_iid
        else:
            f = np.sqrt(np.maximum(d_iid / d_mod, 1.0))
            cov_d = cov_model * np.outer(f, f)
        try:
            info_d = np.linalg.inv(cov_d)
            post = np.linalg.inv(info_d + self._prior_info)
        except np.linalg.LinAlgError:
            return big, beta
        beta_post = post @ (info_d @ beta_d + self._prior_vec)
        if not np.all(np.isfinite(beta_post)):
            return big, beta
        return post, beta_post

    def _check_level_jump(self) -> None:
        if self.level_jump_mps is None or self._beta is None or not self._plausible:
            return
        if self._span < 1.0 or self._t_last_inlier is None:
            return
        n = self._nb
        t_in = self._t_last_inlier - self._origin
        sigma = self._noise_sigma()
        tail = (self._bt[:n] > t_in) & (self._bnu[:n] > 0) & np.isfinite(self._bv[:n])
        if math.isfinite(sigma):
            tail &= ~((self._bsp[:n] > self.spread_gate * sigma) & (self._bnok[:n] >= 5))
        ti = np.flatnonzero(tail)
        if ti.size < 3:
            return
        tt = self._bt[ti]
        if tt.max() - tt.min() < self.level_jump_hold_s:
            return
        if ti.size < 0.7 * (tt.max() - tt.min()) / self.bin_s:
            return
        x = tt - (self.t_ref - self._origin)
        r = self._bv[ti] - self._beta[0] - self._beta[1] * x
        med = float(np.median(r))
        if abs(med) < self.level_jump_mps:
            return
        if 1.4826 * float(np.median(np.abs(r - med))) > self.level_jump_mps / 3.0:
            return
        # re-feed the bins from the jump on to a new car
        first = int(ti[0])
        keep = slice(first, n)
        saved = {name: getattr(self, name)[keep].copy() for name in self._COLUMNS}
        pending = self._pending
        t_last, t_last_ok, t_last_p = self._t_last, self._t_last_ok, self._t_last_present
        last_closed = self._last_closed
        t_new = float(saved["_bidx"][0] * self.bin_s + self._origin)
        self.reset(t_new)
        self._append_columns(saved)
        self._pending = pending
        self._t_last, self._t_last_ok, self._t_last_present = t_last, t_last_ok, t_last_p
        self._last_closed = last_closed
        self._events[-1] += " (level jump)"
        self._refit()

    # -- output -----------------------------------------------------------------------------
    def _estimate(self, t_eval: float) -> SpeedEstimate:
        n = self._nb
        n_recv = int(self._bnt[:n].sum()) + (0 if self._pending is None
                                             else int(self._pending[0].size))
        notes = list(self._events)
        t_ref = self.t_ref
        if self._beta is None or t_ref is None:
            notes.append("no usable samples yet" if n_recv == 0 or self._t_last_ok is None
                         else "no inlier samples yet")
            if self._implausible_note:
                notes.append(self._implausible_note)
            nan2 = np.full((2, 2), np.nan)
            return SpeedEstimate(
                t_ref=math.nan if t_ref is None else float(t_ref), v0=math.nan, a=math.nan,
                cov=nan2, speed_now=math.nan, position_now=math.nan, inlier_fraction=0.0,
                n_used=0, valid=False, extrapolating=False, note="; ".join(notes),
                t_now=float(t_eval), n_received=n_recv, car_index=self.car_index)
        v0, a = float(self._beta[0]), float(self._beta[1])
        cov = self._cov.copy()
        t_anchor = self._t_start if self._t_start is not None else t_ref
        ta = t_anchor - t_ref
        x_at_ref = self.x_acquire - (v0 * ta + 0.5 * a * ta * ta)
        tau = t_eval - t_ref
        stopped = a < 0.0 and v0 > 0.0 and tau > -v0 / a
        tau_c = -v0 / a if stopped else tau
        speed = 0.0 if stopped else v0 + a * tau
        pos = x_at_ref + v0 * tau_c + 0.5 * a * tau_c * tau_c
        jv = np.zeros(2) if stopped else np.array([1.0, tau])
        jx = np.array([tau_c - ta, 0.5 * (tau_c * tau_c - ta * ta)])
        var_v = float(jv @ cov @ jv)
        var_x = float(jx @ cov @ jx) + self.x_acquire_std ** 2
        cxv = float(jx @ cov @ jv)
        gap = (t_eval - self._t_last_inlier) if self._t_last_inlier is not None else math.nan
        g = max(gap, 0.0) if math.isfinite(gap) else 0.0
        sa2 = self.accel_uncertainty ** 2
        var_v += sa2 * g * g
        var_x += sa2 * g ** 4 / 4.0
        cxv += sa2 * g ** 3 / 2.0
        state_cov = np.array([[var_x, cxv], [cxv, var_v]])
        extrapolating = bool(math.isfinite(gap) and gap > self.max_gap_s)
        n_used = self._n_used
        frac = n_used / n_recv if n_recv else 0.0
        enough = n_used >= self.min_samples and self._span >= self.min_span_s
        # a held (previous, plausible) fit stays valid; the note says it is held
        valid = bool(enough and self._plausible
                     and (not extrapolating or gap <= self.max_extrapolation_s))
        if self._implausible_note:
            notes.append(self._implausible_note)
        if not enough:
            notes.append(f"warming up: {n_used}/{self.min_samples} inlier samples over "
                         f"{self._span:.2f}/{self.min_span_s:.2f} s")
        if extrapolating:
            since_ok = (t_eval - self._t_last_ok) if self._t_last_ok is not None else math.inf
            if since_ok > self.max_gap_s:
                why = f"signal lost: no OK samples for {since_ok:.3f} s"
            else:
                why = "OK samples arrive but all are rejected as outliers"
            notes.append(f"extrapolating {gap:.3f} s past the last inlier ({why})")
            if gap > self.max_extrapolation_s:
                notes.append(f"extrapolated beyond {self.max_extrapolation_s:g} s: not valid")
        if not notes:
            notes.append("ok")
        return SpeedEstimate(
            t_ref=float(t_ref), v0=v0, a=a, cov=cov, speed_now=float(speed),
            position_now=float(pos), inlier_fraction=float(frac), n_used=int(n_used),
            valid=valid, extrapolating=extrapolating, note="; ".join(notes),
            t_now=float(t_eval), x_at_ref=float(x_at_ref),
            speed_std=math.sqrt(max(var_v, 0.0)), position_std=math.sqrt(max(var_x, 0.0)),
            state_cov=state_cov, n_received=n_recv, span_s=float(self._span),
            residual_std=float(self._scale), time_since_inlier=float(gap),
            car_index=self.car_index)
