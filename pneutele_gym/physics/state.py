"""Indices of the plant state vector (SI units; declared in :mod:`pneutele_gym.layout`).

The order of the first six entries is the paper's (eq. 29: x_s, xdot_s, P1, P2, x_v, z); the master's
position and velocity follow. The paper's closed loop (eq. 31) replaces the master by the error states
(integral of e, e, edot): see :mod:`pneutele_gym.stability.studies.paper_loop`.
"""

from pneutele_gym.layout import STATE_NAMES, index

_I = index(STATE_NAMES)
X_XS = _I["x_s"]  #: slave (piston) position x_s [m], 0 <= x_s <= L
X_VS = _I["v_s"]  #: slave velocity xdot_s [m/s]
X_P1 = _I["P1"]  #: absolute pressure in chamber 1 [Pa]
X_P2 = _I["P2"]  #: absolute pressure in chamber 2 [Pa]
X_XV = _I["x_v"]  #: valve spool displacement x_v [m]
X_Z = _I["z"]  #: LuGre mean bristle deflection z [m]
X_XM = _I["x_m"]  #: master position x_m [m]
X_VM = _I["v_m"]  #: master velocity xdot_m [m/s]
NX = len(STATE_NAMES)
