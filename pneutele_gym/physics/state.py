"""Layout of the plant state vector (SI units).

The order of the first six entries is the paper's (eq. 29: x_s, xdot_s, P1, P2, x_v, z); the master's
position and velocity follow. The paper's closed loop (eq. 31) replaces the master by the error states
(integral of e, e, edot): see :mod:`pneutele_gym.analysis`.
"""

X_XS = 0  #: slave (piston) position x_s [m], 0 <= x_s <= L
X_VS = 1  #: slave velocity xdot_s [m/s]
X_P1 = 2  #: absolute pressure in chamber 1 [Pa]
X_P2 = 3  #: absolute pressure in chamber 2 [Pa]
X_XV = 4  #: valve spool displacement x_v [m]
X_Z = 5  #: LuGre mean bristle deflection z [m]
X_XM = 6  #: master position x_m [m]
X_VM = 7  #: master velocity xdot_m [m/s]
NX = 8

STATE_NAMES = ("x_s", "v_s", "P1", "P2", "x_v", "z", "x_m", "v_m")
