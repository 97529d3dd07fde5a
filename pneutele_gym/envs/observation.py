"""Observation layout and scaling of ``PneumaticTeleop-v0`` (one source of truth for env, docs, policies).

Each entry is ``(physical value - offset) / scale``, of order one in normal operation, with the offset and scale of
the parameters the controller knows (``controller_params``, by default the plant's own). The entries are never
clipped. Each has a physical range on the plant: x_s lies in its stroke [0, L], u_smc and u_prev in the command
range [-u_max, u_max] (the piston is held in its stroke, commands are saturated); the others are far outside anything
the rig can reach (a tracking error of 2 L, 100 m/s, 1e7 N, ...). The Box bound of an entry is the largest
|observation| its physical range gives under the controller's scaling (:func:`obs_bounds`): with the controller's
model equal to the plant it is the bound of :data:`pneutele_gym.layout.OBSERVATION` (1, exactly, for x_s, u_smc and
u_prev), and it follows the parameters otherwise (a longer stroke, a controller that assumes a shorter one, a lower
supply pressure, a smaller valve gain or command range). The environment raises an error if a state ever leaves
them, so nothing physical is silently lost and nothing unphysical is silently passed on.
"""

from __future__ import annotations

import numpy as np

from pneutele_gym.layout import OBSERVATION, OBSERVATION_NAMES, OBSERVATION_SCALING, index
from pneutele_gym.params import PneumaticParams

#: name, unit, meaning, bound |obs| <= bound of the Box (from :data:`pneutele_gym.layout.OBSERVATION`)
OBS_FIELDS: tuple[tuple[str, str, str, float], ...] = tuple((f[0], f[2], f[3], f[4]) for f in OBSERVATION)
OBS_NAMES = OBSERVATION_NAMES
OBS_INDEX = index(OBS_NAMES)
#: [m] the stroke at which the tracking error's bound is the layout's (100 x 1 cm = 1 m = 2 L): |e| <= 2 L.
_NOMINAL_STROKE = 0.5
#: [rad/s] the surface bandwidth at and below which the sliding variable's bound is the layout's (the paper's 60)
_NOMINAL_DELTA = 60.0
#: Entries whose physical range is exact (a state beyond it is impossible, not merely far-fetched).
EXACT_ENTRIES = ("x_s", "u_smc", "u_prev")


def obs_offset_scale(p: PneumaticParams) -> tuple[np.ndarray, np.ndarray]:
    """(offset, scale) arrays such that obs = (value - offset) / scale, values in SI units and volts
    (:data:`pneutele_gym.layout.OBSERVATION_SCALING` for the parameters ``p``)."""
    pairs = [OBSERVATION_SCALING[n](p) for n in OBS_NAMES]
    return np.array([o for o, _ in pairs]), np.array([s for _, s in pairs])


def physical_ranges(plant: PneumaticParams, margin: float = 0.0, delta: float = _NOMINAL_DELTA
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-width) of each entry's physical range on ``plant``, in SI units and volts.

    The range of entry j is ``offset_j +- bound_j scale_j`` with the plant's own scaling and the layout's bound,
    except the tracking error, whose range is +-2 L (the layout's 1 m at the nominal 0.5 m stroke), and the sliding
    variable, whose bound grows as delta^3 above delta = 60 rad/s (see :func:`obs_bounds`). ``margin``
    widens x_s and u_prev by that fraction of the stroke and of the command range on each side (what
    ``set_state`` admits for finite-difference perturbations).
    """
    off, sc = obs_offset_scale(plant)
    half = np.array([f[3] for f in OBS_FIELDS], dtype=np.float64) * sc
    half[OBS_INDEX["e"]] *= plant.L / _NOMINAL_STROKE
    if delta > _NOMINAL_DELTA:
        half[OBS_INDEX["S"]] *= (delta / _NOMINAL_DELTA) ** 3
    if margin:
        for name in ("x_s", "u_prev"):
            j = OBS_INDEX[name]
            half[j] *= 1.0 + 2.0 * margin if name == "x_s" else 1.0 + margin
    return off, half


def obs_bounds(
    plant: PneumaticParams | None = None, controller: PneumaticParams | None = None, margin: float = 0.0,
    delta: float = _NOMINAL_DELTA,
) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of the observation Box for a ``plant`` observed with the ``controller``'s
    scaling (default: the paper's parameters; ``controller`` defaults to ``plant``).

    high_j = |centre_j - offset_j| / scale_j + half_j / scale_j, with the plant's physical range (centre, half) of
    :func:`physical_ranges` and the controller's (offset, scale): the largest |observation| the range gives. When
    the two agree in an entry's offset and scale the bound is the layout's exactly (for the error, times L / 0.5 m);
    otherwise it is rounded one float32 step outward, so that a value on the edge of its range, computed in
    float64 and rounded to float32, never falls outside. The sliding variable S = e_ddot + 2 delta e_dot +
    delta^2 e + delta^3 int_e (eq. 12) weighs the error's integral by delta^3: its bound is the layout's times
    (delta / 60 rad/s)^3 for an SMC bandwidth ``delta`` above the paper's 60 rad/s.
    """
    p = plant if plant is not None else PneumaticParams()
    c = controller if controller is not None else p
    centre, half = physical_ranges(p, margin, delta)
    off_c, sc_c = obs_offset_scale(c)
    off_p, sc_p = obs_offset_scale(p)
    ratio = half / sc_p  # the range in the plant's own units: the layout's bound (x L / 0.5 m for e)
    hi64 = np.abs(centre - off_c) / sc_c + ratio * (sc_p / sc_c)
    hi = hi64.astype(np.float32)
    same = (off_p == off_c) & (sc_p == sc_c)
    up = hi.astype(np.float64) < hi64
    bump = ~same | up
    hi[bump] = np.nextafter(hi[bump], np.float32(np.inf))
    return -hi, hi
