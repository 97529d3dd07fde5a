"""Index constants of every vector layout of the compiled code. GENERATED: do not edit.

Written by ``python -m pneutele_gym.layout --write`` from the layouts of :mod:`pneutele_gym.layout` and the
fields of :class:`pneutele_gym.params.PneumaticParams`; ``tests/docs/test_layout.py`` fails when this file
differs from what the generator writes. One constant per entry, named by its vocabulary's rule
(:data:`pneutele_gym.layout.RULES`), and each layout's length. Plain module-level ints, which numba folds
into the compiled code as constants.
"""

from typing import Final

# the plant state (STATE): X_<symbol>
X_XS: Final = 0  # x_s
X_VS: Final = 1  # v_s
X_P1: Final = 2  # P1
X_P2: Final = 3  # P2
X_XV: Final = 4  # x_v
X_Z: Final = 5  # z
X_XM: Final = 6  # x_m
X_VM: Final = 7  # v_m
NX: Final = 8

# the parameters (PneumaticParams.as_array(): its fields, then params.DERIVED): P_<field>
P_V0: Final = 0  # V0
P_A: Final = 1  # A
P_L: Final = 2  # L
P_M: Final = 3  # M
P_C: Final = 4  # C
P_b: Final = 5  # b
P_alpha: Final = 6  # alpha
P_gamma: Final = 7  # gamma
P_R: Final = 8  # R
P_T: Final = 9  # T
P_K_v: Final = 10  # K_v
P_tau: Final = 11  # tau
P_P_a: Final = 12  # P_a
P_P_s: Final = 13  # P_s
P_w: Final = 14  # w
P_B: Final = 15  # B
P_F_c: Final = 16  # F_c
P_F_s: Final = 17  # F_s
P_v_sv: Final = 18  # v_sv
P_sigma_0: Final = 19  # sigma_0
P_sigma_1: Final = 20  # sigma_1
P_m_m: Final = 21  # m_m
P_b_m: Final = 22  # b_m
P_k_m: Final = 23  # k_m
P_K_fs: Final = 24  # K_fs
P_subsonic_exponent: Final = 25  # subsonic_exponent
P_u_max: Final = 26  # u_max
P_gamma_bar: Final = 27  # gamma_bar
P_sqrt_T: Final = 28  # sqrt_T
P_choked_gain: Final = 29  # choked_gain
P_subsonic_gain: Final = 30  # subsonic_gain
P_gamma_RT: Final = 31  # gamma_RT
P_alpha_gamma_A: Final = 32  # alpha_gamma_A
P_inv_M: Final = 33  # inv_M
P_inv_m_m: Final = 34  # inv_m_m
P_inv_tau: Final = 35  # inv_tau
P_inv_v_sv: Final = 36  # inv_v_sv
N_PARAMS: Final = 37

# the signals of a copy (SIGNALS): SIG_<symbol>
SIG_XS: Final = 0  # x_s
SIG_VS: Final = 1  # v_s
SIG_AS: Final = 2  # a_s
SIG_P1: Final = 3  # P1
SIG_P2: Final = 4  # P2
SIG_XV: Final = 5  # x_v
SIG_Z: Final = 6  # z
SIG_XM: Final = 7  # x_m
SIG_VM: Final = 8  # v_m
SIG_AM: Final = 9  # a_m
SIG_FEXT: Final = 10  # F_ext
SIG_FM: Final = 11  # F_m
SIG_FH: Final = 12  # F_h
SIG_FENVMASTER: Final = 13  # F_env_master
SIG_USMC: Final = 14  # u_smc
SIG_USMCRAW: Final = 15  # u_smc_raw
SIG_S: Final = 16  # S
SIG_INTE: Final = 17  # int_e
SIG_E: Final = 18  # e
SIG_STOPHITS: Final = 19  # stop_hits
SIG_EDOT: Final = 20  # e_dot
SIG_UPREV: Final = 21  # u_prev
N_SIG: Final = 22

# the info row (INFO_NAMES): INFO_<symbol>
INFO_T: Final = 0  # t
INFO_XM: Final = 1  # x_m
INFO_XS: Final = 2  # x_s
INFO_VM: Final = 3  # v_m
INFO_VS: Final = 4  # v_s
INFO_AM: Final = 5  # a_m
INFO_AS: Final = 6  # a_s
INFO_P1: Final = 7  # P1
INFO_P2: Final = 8  # P2
INFO_XV: Final = 9  # x_v
INFO_Z: Final = 10  # z
INFO_FEXT: Final = 11  # F_ext
INFO_FM: Final = 12  # F_m
INFO_FH: Final = 13  # F_h
INFO_FENVMASTER: Final = 14  # F_env_master
INFO_USMC: Final = 15  # u_smc
INFO_USMCRAW: Final = 16  # u_smc_raw
INFO_UAPPLIED: Final = 17  # u_applied
INFO_S: Final = 18  # S
INFO_INTE: Final = 19  # int_e
INFO_E: Final = 20  # e
INFO_XD: Final = 21  # x_d
INFO_STOPHITS: Final = 22  # stop_hits
N_INFO: Final = 23

# the observation (OBSERVATION): OBS_<symbol>
OBS_E: Final = 0  # e
OBS_EDOT: Final = 1  # e_dot
OBS_XM: Final = 2  # x_m
OBS_VM: Final = 3  # v_m
OBS_AM: Final = 4  # a_m
OBS_XS: Final = 5  # x_s
OBS_VS: Final = 6  # v_s
OBS_P1: Final = 7  # P1
OBS_P2: Final = 8  # P2
OBS_XV: Final = 9  # x_v
OBS_FEXT: Final = 10  # F_ext
OBS_S: Final = 11  # S
OBS_INTE: Final = 12  # int_e
OBS_USMC: Final = 13  # u_smc
OBS_UPREV: Final = 14  # u_prev
N_OBS: Final = 15

# the estimator's output (ESTIMATE): EST_<symbol>
EST_XS: Final = 0  # x_s
EST_VS: Final = 1  # v_s
EST_AS: Final = 2  # a_s
EST_XM: Final = 3  # x_m
EST_VM: Final = 4  # v_m
EST_AM: Final = 5  # a_m
EST_JM: Final = 6  # j_m
EST_P1: Final = 7  # P1
EST_P2: Final = 8  # P2
EST_FEXT: Final = 9  # F_ext
EST_DFEXT: Final = 10  # dF_ext
N_EST: Final = 11

# the per-step configuration of a copy (CONFIG): C_<word>
C_DT: Final = 0  # dt
C_MODE: Final = 1  # mode
C_RESIDUAL_SCALE: Final = 2  # residual_scale
C_W_TRACKING: Final = 3  # w_tracking
C_W_CHATTERING: Final = 4  # w_chattering
C_W_TRANSPARENCY: Final = 5  # w_transparency
C_S_TRACKING: Final = 6  # s_tracking
C_S_CHATTERING: Final = 7  # s_chattering
C_S_TRANSPARENCY: Final = 8  # s_transparency
N_CFG: Final = 9

# the SMC's gains (SMCGains.as_array(), GAINS): G_<word>
G_DELTA: Final = 0  # delta
G_K_RB: Final = 1  # K_rb
G_A: Final = 2  # a
G_PHI: Final = 3  # phi
N_GAINS: Final = 4
