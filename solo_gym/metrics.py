"""Tracking metrics of one episode (SPEC §5), from simulator ground truth."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def rmse(measured: np.ndarray, reference: np.ndarray) -> float:
    """Return the root-mean-square error of two equal-length signals."""
    measured, reference = np.asarray(measured, float), np.asarray(reference, float)
    if measured.shape != reference.shape or measured.size == 0:
        raise ValueError(f"signals must be non-empty and of one shape, got {measured.shape} and {reference.shape}")
    return float(np.sqrt(np.mean((measured - reference) ** 2)))


def oscillation_amplitude(
    time: np.ndarray, measured: np.ndarray, reference: np.ndarray, start: float, stop: float
) -> float:
    """Return max |measured − reference| over start ≤ t ≤ stop (paper Fig. 7 reading)."""
    time = np.asarray(time, float)
    window = (time >= start) & (time <= stop)
    if not window.any():
        raise ValueError(
            f"no samples in the window [{start}, {stop}] s (episode covers {time.min():.2f}-{time.max():.2f} s)"
        )
    return float(np.max(np.abs(np.asarray(measured)[window] - np.asarray(reference)[window])))


def normalised_rmse(measured: np.ndarray, reference: np.ndarray) -> float:
    """Return RMSE / max |measured|, the authors' normalised error (0 if the signal is all zero)."""
    peak = float(np.max(np.abs(measured)))
    return rmse(measured, reference) / peak if peak > 0 else 0.0


@dataclass
class EpisodeMetrics:
    """Summary of one episode; velocities in the yaw frame, metres/second and radians/second."""

    duration: float  # seconds simulated
    fell: bool
    fall_time: float | None
    rmse_vx: float
    rmse_vy: float
    rmse_wz: float
    nrmse_vx: float
    peak_torque: float  # newton-metres, max over joints and time

    def as_dict(self) -> dict:
        """Return the metrics as a plain dict."""
        return asdict(self)


def episode_metrics(
    time: np.ndarray, velocity: np.ndarray, command: np.ndarray, torques: np.ndarray, termination: str | None
) -> EpisodeMetrics:
    """Compute the metrics from logged signals: time (T,), velocity and command (T, 3), torques (T, 12)."""
    time, velocity, command = np.asarray(time), np.asarray(velocity), np.asarray(command)
    fell = termination == "fall"
    return EpisodeMetrics(
        duration=float(time[-1]) if time.size else 0.0,
        fell=fell,
        fall_time=float(time[-1]) if fell else None,
        rmse_vx=rmse(velocity[:, 0], command[:, 0]),
        rmse_vy=rmse(velocity[:, 1], command[:, 1]),
        rmse_wz=rmse(velocity[:, 2], command[:, 2]),
        nrmse_vx=normalised_rmse(velocity[:, 0], command[:, 0]),
        peak_torque=float(np.max(np.abs(torques))) if np.size(torques) else 0.0,
    )
