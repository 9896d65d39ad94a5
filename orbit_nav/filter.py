"""The onboard orbit-determination filter: an unscented Kalman filter over the project's
batched propagators, with the engine's thrust scale as a state.

Pure numpy, no rclpy. The state is x = [r (km), v (km/s), s] in ECI, s the engine's
thrust scale (1 = its datasheet; the truth's ``<sc>.thrust_scale`` is not told). Each step:

* **predict**: the 2n + 1 sigma points (Wan and van der Merwe's scaled set) are flown
  together through ``orbit_sim.propagators.propagate`` (two-body + J2, the batch at once:
  the batch-first core makes the unscented transform one call), then the white-acceleration
  process noise of the elapsed time is added (``FilterConfig.accel_sigma_kms2``) and the
  thrust scale's random walk;
* **burn** (a commanded slot burn, at its slot time): each sigma point flies the command
  as the truth flies a burn (``orbit_sim.burns.fly_centred``: constant thrust centred on
  the slot for the commanded duration, the same steering) at its own thrust scale, so the
  scale is observed through the fixes that follow; the execution errors (1σ magnitude and
  pointing, as the simulator's) are three more dimensions of the sigma points, so their
  effect on position as well as velocity is in the covariance;
* **update**: a GNSS fix as an ECI state (``orbit_sim.gnss.fix_to_eci``) is a linear
  measurement of x; its normalised innovation squared (NIS) must pass a χ²(6) gate
  (``gate_prob``, 27.86 at 0.9999), else the fix is rejected and counted. The update is the
  Joseph form. A run of ``reject_run_reset`` rejected fixes means the filter, not the fixes,
  is wrong: it restarts from the last of them; so does a rejected fix while the predicted
  position is ``lost_ratio`` times more uncertain than the fix (after a blind burn in an
  outage).

A covariance that stops being positive definite (or a state that is not finite) resets
the filter to the last fix with a warning (``reset``), so it never reports NaN. During an
outage the filter only predicts, and its covariance grows. Units: km, km/s, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from orbit_sim.burns import fly_centred
from orbit_sim.dynamics import MU_EARTH_KM3_S2
from orbit_sim.propagators import propagate
from orbit_sim.spacecraft import G0_MPS2, burn_duration_s

__all__ = ['FilterConfig', 'OrbitFilter', 'Update', 'chi2_gate']

FloatArray = NDArray[np.float64]
N_STATE = 7


def chi2_gate(prob: float, dof: int = 6) -> float:
    """The χ² value a normalised innovation squared of ``dof`` degrees passes with
    probability ``prob`` (the exact quantile: scipy.special's inverse survival function,
    which imports in milliseconds where scipy.stats takes a second and a half)."""
    from scipy.special import chdtri
    return float(chdtri(dof, 1.0 - prob))


@dataclass(frozen=True)
class FilterConfig:
    """The filter's models and knobs."""

    #: 1σ of the unmodelled acceleration, a white noise (km/s²): the truth and the filter
    #: share two-body + J2, so this only keeps the covariance honest over long gaps.
    accel_sigma_kms2: float = 1e-10
    #: 1σ of the thrust scale at the start, and its random walk (1/sqrt(s)).
    scale_sigma0: float = 0.05
    scale_walk: float = 1e-7
    #: A floor under the burn's 1σ magnitude error (relative): what the filter's burn does
    #: not model exactly (the mass it assumes, the integration), so that a big burn does not
    #: leave it overconfident (without it: NEES above its band for 3 h after sat1's
    #: 1000 m/s burn, 25 % of epochs; with it 0 %).
    burn_sigma_floor: float = 1e-3
    #: The χ²(6) gate: a fix whose NIS is beyond this probability's quantile is rejected.
    gate_prob: float = 0.9999
    #: Fixes rejected in a row after which the filter takes the fix and restarts from it (a
    #: filter that lost the orbit rejects every fix; outliers come alone).
    reject_run_reset: int = 10
    #: A fix that fails the gate while the predicted position is this many times more
    #: uncertain (1σ, over the three axes) than the fix restarts the filter at once: after a
    #: blind burn in an outage the orbit is lost by the prediction, not by the fix.
    lost_ratio: float = 100.0
    #: Unscented transform: spread α, prior β (2: Gaussian), κ.
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    truth_model: str = 'j2'
    mu: float = MU_EARTH_KM3_S2

    def __post_init__(self) -> None:
        for key in ('accel_sigma_kms2', 'scale_sigma0', 'scale_walk', 'burn_sigma_floor'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{key}={value} must be a finite number >= 0')
        if not 0.5 < self.gate_prob < 1.0:
            raise ValueError(f'gate_prob={self.gate_prob} must be in (0.5, 1)')
        if self.truth_model not in ('two_body', 'j2'):
            raise ValueError(f"truth_model must be 'two_body' or 'j2', not {self.truth_model!r}")


@dataclass(frozen=True)
class Update:
    """What one fix did: accepted or rejected by the gate, its NIS, the innovation (km,
    km/s) and, when the covariance was reset, why."""

    accepted: bool
    nis: float
    innovation: FloatArray
    reset: str = ''


class OrbitFilter:
    """One spacecraft's orbit and thrust-scale estimate (see the module docstring)."""

    def __init__(self, config: FilterConfig = FilterConfig()) -> None:
        self.config = config
        self.t_s = math.nan
        self.x = np.full(N_STATE, np.nan)
        self.P = np.full((N_STATE, N_STATE), np.nan)
        self.gate = chi2_gate(config.gate_prob)
        self.accepted = self.rejected = self.resets = 0
        self.last_fix: tuple[float, FloatArray, FloatArray, FloatArray] | None = None
        self.reject_run = 0                 # fixes rejected in a row (divergence watch)

    @property
    def started(self) -> bool:
        return math.isfinite(self.t_s)

    @property
    def thrust_scale(self) -> float:
        return float(self.x[6])

    def start(self, t_s: float, r_km, v_kms, cov6: FloatArray, thrust_scale: float = 1.0) -> None:
        """Start (or restart) from a fix: its state and covariance, the scale as given."""
        self.t_s = float(t_s)
        self.x = np.concatenate([np.asarray(r_km, float), np.asarray(v_kms, float),
                                 [float(thrust_scale)]])
        self.P = np.zeros((N_STATE, N_STATE))
        self.P[:6, :6] = cov6
        self.P[6, 6] = self.config.scale_sigma0 ** 2
        self.last_fix = (self.t_s, self.x[:3].copy(), self.x[3:6].copy(), np.array(cov6))

    # ------------------------------------------------------------------ the transform
    def _weights(self, n: int) -> tuple[float, FloatArray, FloatArray]:
        """(γ, mean weights, covariance weights) of the scaled set of an n-dimensional
        variable (Wan and van der Merwe)."""
        c = self.config
        lam = c.alpha ** 2 * (n + c.kappa) - n
        wm = np.full(2 * n + 1, 0.5 / (n + lam))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = lam / (n + lam) + 1.0 - c.alpha ** 2 + c.beta
        return math.sqrt(n + lam), wm, wc

    def _transform(self, fly, noise_cov: FloatArray | None = None) -> str:
        """Mean and covariance after ``fly(points, noise)``: the sigma points of the state
        (augmented with a zero-mean noise of ``noise_cov`` when given), flown, then
        recombined; '' or why it reset."""
        nw = 0 if noise_cov is None else noise_cov.shape[0]
        n = N_STATE + nw
        cov = np.zeros((n, n))
        cov[:N_STATE, :N_STATE] = self.P
        if nw:
            cov[N_STATE:, N_STATE:] = noise_cov
        gamma, wm, wc = self._weights(n)
        try:
            root = np.linalg.cholesky(cov) * gamma
        except np.linalg.LinAlgError:
            return self.reset('its covariance is not positive definite')
        mean = np.concatenate([self.x, np.zeros(nw)])
        pts = np.vstack([mean, mean + root.T, mean - root.T])
        with np.errstate(all='ignore'):
            out = fly(pts[:, :N_STATE], pts[:, N_STATE:])
        if not np.all(np.isfinite(out)):
            return self.reset('a sigma point flew to a non-finite state')
        self.x = wm @ out
        d = out - self.x
        self.P = (d.T * wc) @ d
        self.P = 0.5 * (self.P + self.P.T)
        return ''

    # ------------------------------------------------------------------ steps
    def predict(self, t_s: float) -> str:
        """Carry the estimate to ``t_s`` (no fix); '' or why it reset."""
        dt = float(t_s) - self.t_s
        if dt <= 0:
            return ''
        model, mu = self.config.truth_model, self.config.mu

        def fly(pts, _noise):
            r, v = propagate(pts[:, :3], pts[:, 3:6], dt, model=model, mu=mu)
            return np.hstack([r, v, pts[:, 6:]])
        why = self._transform(fly)
        q = self.config.accel_sigma_kms2 ** 2
        eye = np.eye(3)
        self.P[:3, :3] += q * dt ** 3 / 3.0 * eye
        self.P[:3, 3:6] += q * dt ** 2 / 2.0 * eye
        self.P[3:6, :3] += q * dt ** 2 / 2.0 * eye
        self.P[3:6, 3:6] += q * dt * eye
        self.P[6, 6] += self.config.scale_walk ** 2 * dt
        self.t_s = float(t_s)
        return why

    def burn(self, dv_kms, *, mass_kg: float, thrust_n: float, isp_s: float,
             steering: str = 'inertial', magnitude_sigma: float = 0.0,
             pointing_sigma_deg: float = 0.0) -> str:
        """A commanded burn ``dv_kms`` (ECI km/s) at the current time (its slot time), flown
        as the truth flies it: for the commanded duration at the datasheet thrust
        (``thrust_n``, from ``mass_kg``), at each sigma point's thrust scale and with the
        execution errors as three more sigma-point dimensions (a magnitude factor and two
        pointing tilts of their 1σ), so their effect on position and velocity is carried
        exactly; '' or why it reset."""
        dv = np.asarray(dv_kms, dtype=np.float64)
        size = float(np.linalg.norm(dv))
        if size == 0.0:
            return ''
        model, mu = self.config.truth_model, self.config.mu
        u = dv / size
        p1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        p1 /= np.linalg.norm(p1)
        p2 = np.cross(u, p1)
        t_b = float(burn_duration_s(mass_kg, size, isp_s, thrust_n))
        sig_p = math.radians(pointing_sigma_deg)
        noise = np.diag([max(magnitude_sigma, self.config.burn_sigma_floor, 1e-9) ** 2, max(sig_p, 1e-9) ** 2,
                         max(sig_p, 1e-9) ** 2])

        x_ve = size / (isp_s * G0_MPS2 / 1000.0)

        def fly(pts, w):
            direction = u + w[:, 1:2] * p1 + w[:, 2:3] * p2
            scale = np.maximum(pts[:, 6], 1e-3)
            if math.isinf(thrust_n):        # an impulse: the scale and the error scale it
                v = pts[:, 3:6] + direction * (size * scale * (1.0 + w[:, 0]))[:, None]
                return np.hstack([pts[:, :3], v, pts[:, 6:]])
            # The magnitude error is one of Δv, flown as the truth flies it: a thrust level
            # that burns its propellant over the commanded time (the rocket equation).
            level = np.expm1(-np.maximum(1.0 + w[:, 0], 1e-3) * x_ve) / math.expm1(-x_ve)
            factor = scale * level
            r, v, _, _ = fly_centred(pts[:, :3], pts[:, 3:6], mass_kg, direction * size,
                                     thrust_n=thrust_n * factor, isp_s=isp_s,
                                     steering=steering, model=model, mu=mu, duration_s=t_b)
            return np.hstack([r, v, pts[:, 6:]])
        return self._transform(fly, noise)

    def update(self, t_s: float, r_km, v_kms, cov6: FloatArray) -> Update:
        """A fix at ``t_s`` (ECI state and its covariance): gated, then a Joseph update."""
        why = self.predict(t_s)
        z = np.concatenate([np.asarray(r_km, float), np.asarray(v_kms, float)])
        nu = z - self.x[:6]
        s = self.P[:6, :6] + cov6
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            return Update(False, math.inf, nu, self.reset('its innovation covariance is '
                                                          'singular'))
        nis = float(nu @ s_inv @ nu)
        if not (math.isfinite(nis) and nis <= self.gate):
            self.rejected += 1
            self.reject_run += 1
            if np.trace(self.P[:3, :3]) > self.config.lost_ratio ** 2 * np.trace(cov6[:3, :3]):
                # The prediction is far less certain than the fix (a blind burn in an
                # outage): the fix, not the gate, is the better state.
                self.reject_run = 0
                sigma_m = math.sqrt(np.trace(self.P[:3, :3])) * 1000.0
                self.start(t_s, r_km, v_kms, cov6, self.x[6])
                self.resets += 1
                return Update(True, nis, nu, f'a fix failed the χ² gate (NIS {nis:.0f}) while '
                              f'the prediction was {sigma_m:.0f} m uncertain: the filter '
                              f'restarted from the fix at t = {t_s:.1f} s')
            if self.reject_run >= self.config.reject_run_reset:
                # Not outliers any more but a filter that lost the orbit: start from this fix.
                self.reject_run = 0
                self.start(t_s, r_km, v_kms, cov6, self.x[6])
                self.resets += 1
                return Update(True, nis, nu, f'{self.config.reject_run_reset} fixes in a row '
                              f'failed the χ² gate (NIS {nis:.0f}): the filter restarted '
                              f'from the fix at t = {t_s:.1f} s')
            return Update(False, nis, nu, why)
        self.reject_run = 0
        gain = self.P[:, :6] @ s_inv
        self.x = self.x + gain @ nu
        keep = np.eye(N_STATE)
        keep[:, :6] -= gain
        self.P = keep @ self.P @ keep.T + gain @ cov6 @ gain.T
        self.P = 0.5 * (self.P + self.P.T)
        self.accepted += 1
        self.last_fix = (float(t_s), z[:3].copy(), z[3:].copy(), np.array(cov6))
        return Update(True, nis, nu, why)

    def reset(self, why: str) -> str:
        """Start again from the last fix (keeping the thrust scale if it is finite); the
        reason, for the caller's warning."""
        self.resets += 1
        scale = self.x[6] if math.isfinite(self.x[6]) else 1.0
        if self.last_fix is None:
            self.t_s = math.nan
            return f'{why}: the filter waits for a fix'
        t, r, v, cov = self.last_fix
        self.start(t, r, v, cov, scale)
        return f'{why}: the filter restarted from the fix at t = {t:.1f} s'
