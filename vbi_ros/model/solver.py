"""Newmark time stepping of the modal structure coupled to the vehicles.

The one stepping kernel of the suite. Unknowns y = [q; z]: modal coordinates q of the
structure (mass-normalised modes) and vehicle DOFs z (from static equilibrium on a rigid
track, positive up). For an axle a at x_a with contact spring k_a, static load f0_a and
vehicle rows B_a, the contact force (compression positive) is

    f_a = k_a (f0_a / k_a + phi(x_a) q - B_a z)      while in contact,  0 when separated

and the equations of motion (eq. 5.39 for the structure, 5.31-5.32 / 4.2 for vehicles)

    q'' + C q' + Omega^2 q = -sum_a phi(x_a) f_a - sum_forces phi(x_p) P_p(t)
    Mv z''                 =  sum_a B_a^T (f_a - f0_a)

Two schemes solve each step:

* ``coupled``: the linear system of the step is assembled with the current contact set
  and solved at once;
* ``iterative``: the thesis's per-step iteration (section 5.1): vehicle and structure
  solved in turn, with tolerance and relaxation, until eq. 5.8 holds.

Unilateral contact (section 4.3): after a trial step, any axle whose contact force would
turn negative (separation) or whose gap would close (re-attachment) has its crossing
instant located within the step by linear interpolation of the contact indicator; the step
is split there, the contact state switched, accelerations made consistent with the new
state, and the rest of the step integrated.

The step-by-step API (:class:`Simulation`) is what the live predictor drives: it can be
given the vehicles' reference positions at the end of each step instead of their motions.
"""
from __future__ import annotations

import dataclasses
import time
from typing import List, Optional

import numpy as np

from .basis import ModalBasis
from .vehicles import VehicleSet


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    dt: float = 5.0e-4
    scheme: str = "coupled"          # coupled | iterative
    beta: float = 0.25               # Newmark beta (the thesis's alpha)
    gamma: float = 0.5               # Newmark gamma (the thesis's beta)
    tolerance: float = 1.0e-8        # iterative: eq. 5.8
    relaxation: float = 1.0          # iterative: eta
    max_iterations: int = 200        # iterative
    contact_loss: bool = True
    gravity: float = 9.81
    t_end: Optional[float] = None
    max_substeps: int = 8            # contact switches located within one step

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"solver.dt: must be > 0, got {self.dt}")
        if self.scheme not in ("coupled", "iterative"):
            raise ValueError(f"solver.scheme: '{self.scheme}' is not coupled or iterative")
        if not (self.beta > 0 and self.gamma >= 0.5):
            raise ValueError("solver.beta must be > 0 and solver.gamma >= 0.5 (stable Newmark)")
        if not self.tolerance > 0:
            raise ValueError("solver.tolerance: must be > 0")
        if not 0 < self.relaxation <= 1:
            raise ValueError("solver.relaxation: must be in (0, 1]")
        if self.t_end is not None and not self.t_end > 0:
            raise ValueError("solver.t_end: must be > 0 or null")
        if not self.gravity >= 0:
            raise ValueError("solver.gravity: must be >= 0")


class ConvergenceError(RuntimeError):
    pass


@dataclasses.dataclass
class State:
    t: float
    y: np.ndarray       # [q; z]
    v: np.ndarray
    a: np.ndarray
    contact: np.ndarray  # bool per axle (force axles always True)
    x_ref: np.ndarray    # vehicle reference positions at t


@dataclasses.dataclass
class Result:
    """Histories of a run, one row per step (row 0 = initial state)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    z: np.ndarray
    zd: np.ndarray
    contact_force: np.ndarray
    contact: np.ndarray
    axle_x: np.ndarray
    iterations: np.ndarray
    substeps: np.ndarray
    basis: ModalBasis
    vehicles: VehicleSet
    wall_time_s: float = 0.0

    def displacement(self, points) -> np.ndarray:
        """w(x, t) at ``points`` (n_t x n_points), m, positive up."""
        return self.q @ self.basis.phi(points).T

    def acceleration(self, points) -> np.ndarray:
        return self.qdd @ self.basis.phi(points).T

    def on_structure(self) -> np.ndarray:
        """True at each step while any axle is on the structure."""
        L = self.basis.length
        return np.any((self.axle_x >= 0) & (self.axle_x <= L), axis=1)

    @property
    def n_steps(self) -> int:
        return self.t.size - 1


def newmark_constants(dt: float, beta: float, gamma: float):
    a0 = 1.0 / (beta * dt * dt)
    a1 = gamma / (beta * dt)
    a2 = 1.0 / (beta * dt)
    a3 = 1.0 / (2.0 * beta) - 1.0
    a4 = gamma / beta - 1.0
    a5 = dt * (gamma / (2.0 * beta) - 1.0)
    return a0, a1, a2, a3, a4, a5


class Simulation:
    """Step-by-step coupled vehicle-structure simulation."""

    def __init__(self, basis: ModalBasis, vehicles: VehicleSet, settings: SolverSettings,
                 t0: float = 0.0):
        self.basis = basis
        self.vehicles = vehicles
        self.settings = settings
        n, nz = basis.n_modes, vehicles.n_dof
        self.n, self.nz = n, nz
        self.Cq = basis.damping_matrix()
        self.Kq = basis.stiffness_matrix()
        self.M = np.zeros((n + nz, n + nz))
        self.M[:n, :n] = np.eye(n)
        self.M[n:, n:] = vehicles.M
        self.C = np.zeros_like(self.M)
        self.C[:n, :n] = self.Cq
        self.spring = ~vehicles.axle_is_force
        self.iterations_last = 0
        self.substeps_last = 0
        x_ref = vehicles.reference_positions(t0)
        contact = np.ones(vehicles.n_axles, dtype=bool)
        y = np.zeros(n + nz)
        v = np.zeros(n + nz)
        a = self._acceleration(t0, x_ref, y, v, contact)
        self.state = State(t0, y, v, a, contact, x_ref)

    # -- assembly ------------------------------------------------------------------------
    def _axle_terms(self, t: float, x_ref: np.ndarray):
        xa = self.vehicles.axle_positions(x_ref)
        phi = self.basis.phi(xa)                          # (n_axles, n)
        P = self.vehicles.applied_forces(t)               # force axles
        return xa, phi, P

    def _system(self, t, x_ref, contact):
        """K(t) and F(t) of the full system for a given contact set."""
        vs = self.vehicles
        n = self.n
        _, phi, P = self._axle_terms(t, x_ref)
        K = np.zeros_like(self.M)
        K[:n, :n] = self.Kq
        F = np.zeros(self.M.shape[0])
        active = self.spring & contact
        if np.any(active):
            G = np.hstack([phi[active], -vs.B[active]])          # (n_active, n + nz)
            K += G.T @ (vs.axle_k[active, None] * G)
            F[:n] -= vs.axle_f0[active] @ phi[active]
        lost = self.spring & ~contact
        if np.any(lost):
            F[n:] -= vs.axle_f0[lost] @ vs.B[lost]
        forces = vs.axle_is_force
        if np.any(forces):
            F[:n] -= P[forces] @ phi[forces]
        return K, F, phi

    def _acceleration(self, t, x_ref, y, v, contact):
        K, F, _ = self._system(t, x_ref, contact)
        rhs = F - self.C @ v - K @ y
        a = np.zeros_like(y)
        n = self.n
        a[:n] = rhs[:n]
        if self.nz:
            a[n:] = np.linalg.solve(self.M[n:, n:], rhs[n:])
        return a

    def contact_indicator(self, y, phi) -> np.ndarray:
        """Force each spring axle would carry if in contact (N); +inf for force axles."""
        vs = self.vehicles
        q, z = y[:self.n], y[self.n:]
        f = vs.axle_f0 + vs.axle_k * (phi @ q - vs.B @ z)
        f[vs.axle_is_force] = np.inf
        return f

    # -- one Newmark step with a fixed contact set ----------------------------------------
    def _solve_coupled(self, s: State, t1, x1, dt, contact):
        a0, a1, a2, a3, a4, a5 = newmark_constants(dt, self.settings.beta, self.settings.gamma)
        K, F, phi = self._system(t1, x1, contact)
        Keff = K + a0 * self.M + a1 * self.C
        rhs = F + self.M @ (a0 * s.y + a2 * s.v + a3 * s.a) + self.C @ (a1 * s.y + a4 * s.v + a5 * s.a)
        y1 = np.linalg.solve(Keff, rhs)
        return y1, phi, 0

    def _solve_iterative(self, s: State, t1, x1, dt, contact):
        st = self.settings
        vs = self.vehicles
        n, nz = self.n, self.nz
        a0, a1, a2, a3, a4, a5 = newmark_constants(dt, st.beta, st.gamma)
        _, phi, P = self._axle_terms(t1, x1)
        active = self.spring & contact
        # structure: (Omega^2 + a0 I + a1 C) q = F_q + history terms
        Ks = self.Kq + a0 * np.eye(n) + a1 * self.Cq
        hs = (a0 * s.y[:n] + a2 * s.v[:n] + a3 * s.a[:n]) + self.Cq @ (a1 * s.y[:n] + a4 * s.v[:n] + a5 * s.a[:n])
        # vehicles: (Kv + a0 Mv) z = sum_active k B^T w - sum_inactive B^T f0 + history
        kact = np.where(active, vs.axle_k, 0.0)
        Kv = (vs.B.T * kact) @ vs.B
        Kv_eff = Kv + a0 * vs.M
        hv = vs.M @ (a0 * s.y[n:] + a2 * s.v[n:] + a3 * s.a[n:])
        f_free = -(vs.B.T @ np.where(self.spring & ~contact, vs.axle_f0, 0.0))
        q_prev = s.y[:n]
        qk = q_prev.copy()
        z = s.y[n:].copy()
        for it in range(1, st.max_iterations + 1):
            w = phi @ qk
            if nz:
                z = np.linalg.solve(Kv_eff, vs.B.T @ (kact * w) + f_free + hv)
            f = np.where(active, vs.axle_f0 + vs.axle_k * (w - vs.B @ z), 0.0)
            f = np.where(vs.axle_is_force, P, f)
            q_new = np.linalg.solve(Ks, hs - phi.T @ f)
            den = np.linalg.norm(q_new - q_prev)
            num = np.linalg.norm(q_new - qk)
            if num <= st.tolerance * max(den, 1e-300) or num == 0.0:
                qk = q_new
                break
            qk = qk + st.relaxation * (q_new - qk)
        else:
            raise ConvergenceError(f"iterative scheme: no convergence in {st.max_iterations} "
                                   f"iterations at t = {t1:.6f} s (lower solver.relaxation or dt)")
        if nz:
            z = np.linalg.solve(Kv_eff, vs.B.T @ (kact * (phi @ qk)) + f_free + hv)
        return np.concatenate([qk, z]), phi, it

    def _newmark_update(self, s: State, y1, dt):
        a0, a1, a2, a3, a4, a5 = newmark_constants(dt, self.settings.beta, self.settings.gamma)
        a_new = a0 * (y1 - s.y) - a2 * s.v - a3 * s.a
        v_new = s.v + dt * ((1 - self.settings.gamma) * s.a + self.settings.gamma * a_new)
        return v_new, a_new

    def _substep(self, s: State, t1, x1, contact):
        dt = t1 - s.t
        solve = self._solve_coupled if self.settings.scheme == "coupled" else self._solve_iterative
        y1, phi, its = solve(s, t1, x1, dt, contact)
        v1, a1 = self._newmark_update(s, y1, dt)
        return State(t1, y1, v1, a1, contact.copy(), x1), phi, its

    # -- public stepping -----------------------------------------------------------------
    def step(self, dt: Optional[float] = None, x_ref: Optional[np.ndarray] = None) -> State:
        """Advance one step of ``dt`` (default settings.dt). ``x_ref``: the vehicles'
        reference positions at the end of the step (default: from their motions)."""
        dt = self.settings.dt if dt is None else float(dt)
        s0 = self.state
        t1 = s0.t + dt
        x1 = self.vehicles.reference_positions(t1) if x_ref is None else np.asarray(x_ref, float)
        total_its = 0
        n_sub = 0
        s = s0
        contact = s0.contact.copy()
        while True:
            x_end = x1
            trial, phi, its = self._substep(s, t1, x_end, contact)
            total_its += its
            if not self.settings.contact_loss:
                s = trial
                break
            g_new = self.contact_indicator(trial.y, phi)
            flips = self.spring & ((contact & (g_new < 0)) | (~contact & (g_new > 0)))
            if not np.any(flips):
                s = trial
                break
            _, phi0, _ = self._axle_terms(s.t, s.x_ref)
            g_old = self.contact_indicator(s.y, phi0)
            with np.errstate(divide="ignore", invalid="ignore"):
                alpha = np.where(flips, g_old / (g_old - g_new), np.inf)
            alpha = np.clip(np.nan_to_num(alpha, nan=0.0, posinf=np.inf), 0.0, np.inf)
            a_min = float(np.min(alpha))
            first = flips & (alpha <= a_min + 1e-9)
            h = t1 - s.t
            if n_sub >= self.settings.max_substeps or a_min * h < 1e-9 * self.settings.dt or a_min >= 1.0:
                # switch now and integrate the rest of the step with the new state
                contact = contact ^ first
                s = dataclasses.replace(s, contact=contact.copy(),
                                        a=self._acceleration(s.t, s.x_ref, s.y, s.v, contact))
                n_sub += 1
                if n_sub > 2 * self.settings.max_substeps:
                    s = trial
                    break
                continue
            tc = s.t + a_min * h
            xc = s.x_ref + a_min * (x1 - s.x_ref)
            mid, _, its = self._substep(s, tc, xc, contact)
            total_its += its
            contact = contact ^ first
            s = dataclasses.replace(mid, contact=contact.copy(),
                                    a=self._acceleration(tc, xc, mid.y, mid.v, contact))
            n_sub += 1
        self.iterations_last = total_its
        self.substeps_last = n_sub
        self.state = s
        return s

    def contact_forces(self, s: Optional[State] = None) -> np.ndarray:
        s = self.state if s is None else s
        _, phi, P = self._axle_terms(s.t, s.x_ref)
        f = self.contact_indicator(s.y, phi)
        f = np.where(s.contact, f, 0.0)
        return np.where(self.vehicles.axle_is_force, P, f)

    def run(self, t_end: Optional[float] = None) -> Result:
        st = self.settings
        if t_end is None:
            t_end = st.t_end if st.t_end is not None else self.vehicles.time_all_left(self.basis.length)
        n_steps = int(np.ceil((t_end - self.state.t) / st.dt - 1e-9))
        if n_steps < 1:
            raise ValueError("solver.t_end: no step to take (t_end is not after the start)")
        n, nz, na = self.n, self.nz, self.vehicles.n_axles
        T = np.empty(n_steps + 1)
        Y = np.empty((n_steps + 1, n + nz))
        V = np.empty_like(Y)
        A = np.empty_like(Y)
        Fc = np.empty((n_steps + 1, na))
        Cs = np.empty((n_steps + 1, na), dtype=bool)
        X = np.empty((n_steps + 1, na))
        its = np.zeros(n_steps + 1, dtype=int)
        subs = np.zeros(n_steps + 1, dtype=int)
        times = self.state.t + st.dt * np.arange(n_steps + 1)
        x_all = self.vehicles.reference_positions(times)

        def record(k, s):
            T[k] = s.t
            Y[k], V[k], A[k] = s.y, s.v, s.a
            Fc[k] = self.contact_forces(s)
            Cs[k] = s.contact
            X[k] = self.vehicles.axle_positions(s.x_ref)

        record(0, self.state)
        t_wall = time.perf_counter()
        for k in range(1, n_steps + 1):
            s = self.step(times[k] - self.state.t, x_all[k])
            its[k] = self.iterations_last
            subs[k] = self.substeps_last
            record(k, s)
        wall = time.perf_counter() - t_wall
        return Result(T, Y[:, :n], V[:, :n], A[:, :n], Y[:, n:], V[:, n:], Fc, Cs, X, its, subs,
                      self.basis, self.vehicles, wall)


def simulate_run(basis: ModalBasis, vehicles: VehicleSet, settings: SolverSettings,
                 t_end: Optional[float] = None) -> Result:
    return Simulation(basis, vehicles, settings).run(t_end)
