"""Earth rate about the gyro's sensitive axis.

Frame: local north-east-down (NED). The Earth rate vector is ``OMEGA_E (cos lat, 0, -sin lat)``.
The sensitive axis lies in the platform's plane at ``heading`` (clockwise from north, rad),
raised by ``elevation`` (rad, positive up) above that plane. The platform's rotation axis may lean
from the vertical by ``tilt`` (rad) towards azimuth ``tilt_azimuth`` (rad): the platform frame is
the level frame rotated so that its up direction points there. With no tilt the rate is
``OMEGA_E (cos lat cos el cos h + sin lat sin el)``.
"""

import numpy as np

from contract.params import OMEGA_E

__all__ = ["OMEGA_E", "earth_rate_ned", "axis_vector", "earth_rate"]



def earth_rate_ned(latitude):
    """Earth-rate vector (rad/s) in NED at ``latitude`` (rad)."""
    return OMEGA_E * np.array([np.cos(latitude), 0.0, -np.sin(latitude)])


def _tilt_matrix(tilt, tilt_azimuth):
    """Rotation (NED) taking the down axis to the platform's down axis (rotation axis leaning)."""
    # Rotation by `tilt` about the horizontal axis perpendicular to the lean direction, chosen so
    # that up (0, 0, -1) goes to (sin t cos az, sin t sin az, -cos t).
    k = np.array([np.sin(tilt_azimuth), -np.cos(tilt_azimuth), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(tilt) * kx + (1.0 - np.cos(tilt)) * (kx @ kx)


def axis_vector(heading, *, elevation=0.0, tilt=0.0, tilt_azimuth=0.0):
    """Unit vector(s) of the sensitive axis in NED, shape (..., 3); angles in rad."""
    h = np.asarray(heading, dtype=float)
    level = np.stack([np.cos(elevation) * np.cos(h), np.cos(elevation) * np.sin(h),
                      np.broadcast_to(-np.sin(elevation), h.shape)], axis=-1)
    if tilt == 0.0:
        return level
    return level @ _tilt_matrix(tilt, tilt_azimuth).T


def earth_rate(*, latitude, heading, elevation=0.0, tilt=0.0, tilt_azimuth=0.0):
    """Earth-rate component (rad/s) about the sensitive axis; ``heading`` may be an array."""
    return axis_vector(heading, elevation=elevation, tilt=tilt,
                       tilt_azimuth=tilt_azimuth) @ earth_rate_ned(latitude)
