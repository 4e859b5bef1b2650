"""Candidate sources of the paper's per-frame UKF−EKF gaps (spikes of 0.4–1), measured one by one.

Run with ``nice .venv/bin/python -m bench.reproduction.spike_candidates OUT.json``. Every
candidate runs on the per-landmark 3-state problem (state = one landmark's position, the
random-walk model x_{k+1} = x_k + v_k Δt + w_k, z = x + n): the models are axis- and
landmark-separable, so the paper's 162-state filter is 54 such filters. Filters here are batched
over landmarks × realizations, with per-landmark covariances (B, 3, 3), and written out from their
equations:

- ``kf``: the EKF of the linear model (= the KF): P⁻ = P + Q, K = P⁻(P⁻ + R)⁻¹ (pinhole: H the
  Jacobian of π at x⁻);
- ``ukf``: Merwe's scaled UKF (α, β = 2, κ = 0), sigma points redrawn from (x⁻, P⁻) before the
  update, sums in deviation form (χ − x), so no cancellation enters;
- ``ukf145``: filterpy 1.4.5's ``UnscentedKalmanFilter``: ``predict`` keeps ``sigmas_f = f(χ(x,
  P))`` and ``update`` passes those same points through h, so S = Σ W (h(χ_f) − ẑ)² + R and
  P_xz = Σ W (χ_f − x⁻)(h(χ_f) − ẑ)ᵀ miss Q (for F = H = I: S = P + R, P_xz = P, with P the
  previous posterior).

Candidates (each: largest per-frame MSE gap UKF − EKF, its sign and where it falls):

1. filterpy 1.4.5's UKF against the KF, same noise;
2. separate noise draws (EKF on seed 0, UKF on seed 1) with 1, 3, 5, 20 realizations, per frame;
3. random velocity drawn inside the process function, v ~ N(0, σ_v² I) once per sigma point for
   the UKF and once per step for the EKF (Q kept as the model states), α = 1e-3 and 0.1, on the
   slowest and the fastest video of user 1;
4. P reset to P0 every frame; Q too small (σ_w = σ_v Δt = 1 µm); a pinhole h (2D pixels, σ = 1 px).
"""

import argparse
import json
import time

import numpy as np

from face_filter.core.filters.models import FilterConfig
from face_filter.core.metrics import mse_mm2
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.data.synthetic import CAMERA
from face_filter.research.paper import run_filter_sequence

N = 3  # state dimension per landmark


# -- filters ------------------------------------------------------------------------------------


def merwe_weights(alpha: float, beta: float = 2.0, kappa: float = 0.0):
    lam = alpha**2 * (N + kappa) - N
    wm = np.full(2 * N + 1, 0.5 / (N + lam))
    wc = wm.copy()
    wm[0] = lam / (N + lam)
    wc[0] = wm[0] + 1.0 - alpha**2 + beta
    return N + lam, wm, wc


def sigma_offsets(P: np.ndarray, scale: float) -> np.ndarray:
    """(B, 2n+1, n) offsets χ − x: 0, ±columns of chol(scale·P) (filterpy: rows of its upper
    factor, the same vectors). Raises LinAlgError if any P is not positive definite."""
    L = np.linalg.cholesky(scale * P)
    cols = np.swapaxes(L, -1, -2)  # (B, n, n): row i = column i of L
    return np.concatenate([np.zeros_like(cols[:, :1]), cols, -cols], axis=1)


class BatchFilter:
    """x (B, 3), P (B, 3, 3); ``kind`` kf / ukf / ukf145; ``h`` None (identity) or a pinhole."""

    def __init__(self, kind, x0, p0, q, r, alpha=1e-3, pinhole=False, rng=None, sigma_v=0.0):
        self.kind, self.q, self.r, self.pinhole = kind, q, r, pinhole
        self.x = np.array(x0, dtype=float)
        self.P = np.broadcast_to(p0 * np.eye(N), (len(x0), N, N)).copy()
        self.scale, self.wm, self.wc = merwe_weights(alpha)
        self.rng, self.sigma_v = rng, sigma_v  # random velocity inside f (candidate 3)

    def h(self, x):
        if not self.pinhole:
            return x
        return CAMERA.focal_length * x[..., :2] / x[..., 2:3] + CAMERA.principal_point

    def jacobian(self, x):
        f, (X, Y, Z) = CAMERA.focal_length, np.moveaxis(x, -1, 0)
        J = np.zeros(x.shape[:-1] + (2, 3))
        J[..., 0, 0], J[..., 0, 2] = f[0] / Z, -f[0] * X / Z**2
        J[..., 1, 1], J[..., 1, 2] = f[1] / Z, -f[1] * Y / Z**2
        return J

    def f(self, x, dt, per_point: bool):
        if not self.sigma_v:
            return x
        shape = x.shape if per_point else x.shape[:1] + (1,) * (x.ndim - 2) + x.shape[-1:]
        return x + self.sigma_v * dt * self.rng.standard_normal(shape)

    def step(self, z, dt, reset_p0=None):
        if reset_p0 is not None:
            self.P = np.broadcast_to(reset_p0 * np.eye(N), self.P.shape).copy()
        Q = self.q * np.eye(N)
        m = z.shape[-1]
        R = self.r * np.eye(m)
        if self.kind == "kf":
            self.x = self.f(self.x, dt, per_point=False)
            self.P = self.P + Q
            H = self.jacobian(self.x) if self.pinhole else np.broadcast_to(np.eye(N), self.P.shape)
            zp = self.h(self.x)
            S = H @ self.P @ np.swapaxes(H, -1, -2) + R
            Pxz = self.P @ np.swapaxes(H, -1, -2)
        else:
            chi = self.x[:, None] + sigma_offsets(self.P, self.scale)
            chi_f = self.f(chi, dt, per_point=True)
            x_prior = self.x + np.einsum("i,bij->bj", self.wm, chi_f - self.x[:, None])
            d = chi_f - x_prior[:, None]
            P_prior = np.einsum("i,bij,bik->bjk", self.wc, d, d) + Q
            if self.kind == "ukf":  # redraw from the prior
                chi_f = x_prior[:, None] + sigma_offsets(P_prior, self.scale)
            hz = self.h(chi_f)
            h0 = hz[:, 0]
            zp = h0 + np.einsum("i,bij->bj", self.wm, hz - h0[:, None])
            dz = hz - zp[:, None]
            S = np.einsum("i,bij,bik->bjk", self.wc, dz, dz) + R
            Pxz = np.einsum("i,bij,bik->bjk", self.wc, chi_f - x_prior[:, None], dz)
            self.x, self.P = x_prior, P_prior
        K = np.linalg.solve(np.swapaxes(S, -1, -2), np.swapaxes(Pxz, -1, -2))
        K = np.swapaxes(K, -1, -2)
        self.x = self.x + np.einsum("bij,bj->bi", K, z - zp)
        self.P = self.P - K @ S @ np.swapaxes(K, -1, -2)


def run(kind, truth, z, config, dt, **kw):
    """Filter z (R, T, L, m) → per-frame MSE (R, T) mm² against truth (T, L, 3); frame 0
    initialises x at ``x0`` (the 3D measurement) with P0."""
    reps, frames, landmarks = z.shape[:3]
    x0 = kw.pop("x0", z[:, 0]).reshape(-1, N)
    reset = kw.pop("reset_p0", None)
    filt = BatchFilter(
        kind,
        x0,
        config.initial_covariance,
        config.velocity_noise_std**2 * dt**2 + config.process_noise_std**2,
        config.measurement_noise_std**2 if z.shape[-1] == 3 else kw.pop("r_px2"),
        **kw,
    )
    est = np.empty((reps, frames, landmarks, N))
    est[:, 0] = filt.x.reshape(reps, landmarks, N)
    for k in range(1, frames):
        filt.step(z[:, k].reshape(-1, z.shape[-1]), dt, reset)
        est[:, k] = filt.x.reshape(reps, landmarks, N)
    return mse_mm2(est, truth[None])


def gap_record(ukf_mse, ekf_mse, name, setting, **extra):
    """Largest |UKF − EKF| of the per-frame MSE (mean over realizations), sign and frame."""
    gap = np.mean(ukf_mse, axis=0) - np.mean(ekf_mse, axis=0)
    k = int(np.nanargmax(np.abs(gap)))
    return {
        "candidate": name,
        "setting": setting,
        "max_gap_mm2": float(abs(gap[k])),
        "sign": "UKF higher" if gap[k] > 0 else "UKF lower",
        "frame": k,
        "ekf_mean_mm2": float(np.nanmean(ekf_mse)),
        "ukf_mean_mm2": float(np.nanmean(ukf_mse)),
        "frames_gap_above_0.4": int(np.sum(np.abs(gap) > 0.4)),
        **extra,
    }


# -- candidates ---------------------------------------------------------------------------------


def filterpy_145(db, config, realizations, dts):
    rows = []
    for dt_name, dt in dts.items():
        for video in (1, 7):
            truth = ground_truth_m(db, 1, video)
            z = gaussian_measurements(truth, config.measurement_noise_std, 0, 1, video, range(3))
            z = z[:realizations]
            ekf = run("kf", truth, z, config, dt)
            for alpha in (1e-3, 1.0):
                u145 = run("ukf145", truth, z, config, dt, alpha=alpha)
                ukf = run("ukf", truth, z, config, dt, alpha=alpha)
                setting = f"user 1 video {video}, dt {dt_name}, alpha {alpha:g}, R={len(z)}"
                rows.append(gap_record(u145, ekf, "filterpy 1.4.5 UKF (no redraw)", setting))
                rows.append(gap_record(ukf, ekf, "UKF with redraw (filterpy 2.0)", setting))
    return rows


def separate_draws(db, config, users, dt_s):
    """Per user: EKF on seed 0, UKF on seed 1, first R realizations, every video; the largest
    per-frame |gap| over the user's 12 × 300 frames."""
    rows = []
    stamps = frame_stamps_ns(300, 30.0)
    for user in users:
        per_r = {r: [] for r in (1, 3, 5, 20)}
        for video in db.videos(user):
            truth = ground_truth_m(db, user, video)
            mse = {}
            for kind, seed in (("ekf", 0), ("ukf", 1)):
                z = gaussian_measurements(
                    truth, config.measurement_noise_std, seed, user, video, range(20)
                )
                est = run_filter_sequence(kind, config, z, stamps, dt_s)
                mse[kind] = mse_mm2(est, truth[None])  # (20, T)
            for r in per_r:
                per_r[r].append(mse["ukf"][:r].mean(0) - mse["ekf"][:r].mean(0))
        for r, gaps in per_r.items():
            gaps = np.concatenate(gaps)  # the user's videos back to back
            k = int(np.argmax(np.abs(gaps)))
            rows.append(
                {
                    "candidate": "separate noise draws (EKF seed 0, UKF seed 1)",
                    "setting": f"user {user}, dt {dt_s:g}, {r} realizations",
                    "max_gap_mm2": float(abs(gaps[k])),
                    "sign": "UKF higher" if gaps[k] > 0 else "UKF lower",
                    "frame": f"video {k // 300 + 1} frame {k % 300}",
                    "realizations": r,
                    "user": user,
                    "frames_gap_above_0.4": int(np.sum(np.abs(gaps) > 0.4)),
                }
            )
    return rows


def landmark_speed(db, user, video):
    truth = ground_truth_m(db, user, video)
    return float(np.sqrt(np.mean(np.diff(truth, axis=0) ** 2)) * 30.0)  # m/s per coordinate


def random_velocity(db, config, realizations, dt):
    speeds = {v: landmark_speed(db, 1, v) for v in db.videos(1)}
    slow, fast = min(speeds, key=speeds.get), max(speeds, key=speeds.get)
    rows = []
    for label, video in (("slowest", slow), ("fastest", fast)):
        truth = ground_truth_m(db, 1, video)
        z = gaussian_measurements(
            truth, config.measurement_noise_std, 0, 1, video, range(realizations)
        )
        for alpha in (1e-3, 0.1):
            setting = (
                f"user 1 video {video} ({label}, {speeds[video] * 1000:.0f} mm/s RMS), "
                f"dt {dt:g}, alpha {alpha:g}, R={realizations}"
            )
            common = dict(sigma_v=config.velocity_noise_std)
            ekf = run("kf", truth, z, config, dt, rng=np.random.default_rng(1), **common)
            try:
                ukf = run(
                    "ukf",
                    truth,
                    z,
                    config,
                    dt,
                    alpha=alpha,
                    rng=np.random.default_rng(2),
                    **common,
                )
            except np.linalg.LinAlgError as exc:
                frame = _failing_frame(truth, z, config, dt, alpha, common)
                rows.append(
                    {
                        "candidate": "random velocity inside f (per sigma point / per step)",
                        "setting": setting,
                        "max_gap_mm2": None,
                        "sign": f"UKF fails: LinAlgError ({exc}) at frame {frame}",
                        "frame": frame,
                        "ekf_mean_mm2": float(np.mean(ekf)),
                    }
                )
                continue
            rows.append(
                gap_record(
                    ukf,
                    ekf,
                    "random velocity inside f (per sigma point / per step)",
                    setting,
                    ukf_frames_above_0_4=int(np.sum(ukf.mean(0) > 0.4)),
                    ekf_frames_above_0_4=int(np.sum(ekf.mean(0) > 0.4)),
                )
            )
    return rows


def _failing_frame(truth, z, config, dt, alpha, common):
    filt = BatchFilter(
        "ukf",
        z[:, 0].reshape(-1, N),
        config.initial_covariance,
        config.velocity_noise_std**2 * dt**2 + config.process_noise_std**2,
        config.measurement_noise_std**2,
        alpha=alpha,
        rng=np.random.default_rng(2),
        **common,
    )
    for k in range(1, z.shape[1]):
        try:
            filt.step(z[:, k].reshape(-1, N), dt)
        except np.linalg.LinAlgError:
            return k
    return None


def other_candidates(db, config, realizations, dt):
    rows = []
    truth = ground_truth_m(db, 1, 1)
    z = gaussian_measurements(truth, config.measurement_noise_std, 0, 1, 1, range(realizations))
    tag = f"user 1 video 1, dt {dt:g}, R={realizations}"
    p0 = config.initial_covariance
    rows.append(
        gap_record(
            run("ukf", truth, z, config, dt, reset_p0=p0),
            run("kf", truth, z, config, dt, reset_p0=p0),
            "P reset to P0 every frame",
            tag,
        )
    )
    small = config.with_changes(process_noise_std=1e-6, velocity_noise_std=1e-6 / dt)
    for kind, name in (("ukf", "Q too small (sigma_w = sigma_v dt = 1 um)"),):
        rows.append(
            gap_record(run(kind, truth, z, small, dt), run("kf", truth, z, small, dt), name, tag)
        )
        rows.append(
            gap_record(
                run("ukf145", truth, z, small, dt),
                run("kf", truth, z, small, dt),
                name + ", filterpy 1.4.5 UKF",
                tag,
            )
        )
    # pinhole h: 2D pixels with 1 px noise, the state initialised at the first 3D measurement
    f, c = CAMERA.focal_length, CAMERA.principal_point
    px = f * truth[..., :2] / truth[..., 2:3] + c
    rng = np.random.default_rng(7)
    u = px[None] + rng.standard_normal((realizations,) + px.shape)
    for alpha in (1e-3, 1.0):
        ekf = run("kf", truth, u, config, dt, x0=z[:, 0], pinhole=True, r_px2=1.0)
        ukf = run("ukf", truth, u, config, dt, x0=z[:, 0], pinhole=True, r_px2=1.0, alpha=alpha)
        rows.append(gap_record(ukf, ekf, "pinhole h (2D, 1 px)", f"{tag}, alpha {alpha:g}"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    args = parser.parse_args()
    db = open_database("")
    config = FilterConfig()
    started = time.perf_counter()
    out = {"config": config.__dict__, "rows": []}
    for name, rows in (
        ("filterpy 1.4.5", lambda: filterpy_145(db, config, 3, {"0.01": 0.01, "1/30": 1 / 30})),
        ("separate draws", lambda: separate_draws(db, config, (1, 2, 3, 4), 0.01)),
        ("random velocity", lambda: random_velocity(db, config, 3, 0.01)),
        ("others", lambda: other_candidates(db, config, 3, 0.01)),
    ):
        t = time.perf_counter()
        part = rows()
        out["rows"] += part
        for r in part:
            print(json.dumps(r), flush=True)
        print(f"# {name}: {time.perf_counter() - t:.1f} s", flush=True)
    out["wall_s"] = round(time.perf_counter() - started, 1)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
