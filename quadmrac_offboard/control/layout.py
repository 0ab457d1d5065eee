"""Index layout of the flat float64 vectors the compiled step function works on.

Flat vectors keep the step callable from numba loops (batch runs) and from Python (online
control, replay) at the same cost. Every index has a name here; nothing else hard-codes one.
"""

from __future__ import annotations

AXES = ("roll", "pitch", "yaw")
AX_ROLL, AX_PITCH, AX_YAW = range(3)
N_AXES = 3

# Measurement vector (what the vehicle reports), SI units, z positive up.
M_PHI, M_PHI_D, M_THETA, M_THETA_D, M_PSI, M_PSI_D, M_Z, M_Z_D = range(8)
N_MEAS = 8

# Command vector.
C_R_ROLL, C_R_PITCH, C_R_YAW, C_Z_REF, C_FREEZE = range(5)
N_CMD = 5  # C_FREEZE != 0 holds adaptation and reference model (link loss)

# Setpoint vector: total thrust (N), τx, τy (differential thrust, N), τz (N·m) as in (8)-(12).
U_F, U_TX, U_TY, U_TZ = range(4)
N_U = 4

# Controller state vector.
S_XM = 0  # xm of axis i at S_XM + 2 i (angle, rate)
S_THETA = 6  # Θ̂ of axis i at S_THETA + i
S_PID_I = 9  # altitude integrator (m·s)
S_YAW_RAW = 10  # last raw yaw measurement, for unwrapping
S_YAW_UNWRAP = 11  # unwrapped yaw
S_INIT = 12  # 0 until the first good measurement
S_U_LAST = 13  # last setpoint (4 values)
# The reference models' one-step transition for the last dt (a cache, see step.py):
# S_RM_DT holds that dt; axis i's T00, T01, T10, T11, s0, s1 follow at S_RM + 6 i.
# Whoever changes Am or Bm of a running controller must set S_RM_DT to 0 (nothing does).
S_RM_DT = 17
S_RM = 18
# The extended law's estimates (control/extended_law.py), axis i at S_EXT + N_EXT_STATE i:
# ΔKx0, ΔKx1, ΔKr (the adapted gains less the nominal design's) and the bias d̂; its Θ̂
# is the paper's, at S_THETA + i. Zero for the paper's structure (nothing reads them).
S_EXT = 36
N_EXT_STATE = 4
EX_DKX0, EX_DKX1, EX_DKR, EX_BIAS = range(N_EXT_STATE)
# The gyro-aided angle estimate of axis i (step.py: gyro_aided_angles; unused while the
# axis's P_ANGLE_K is 0, the measured angle then goes to the law as the paper has it).
S_ANGLE_EST = S_EXT + 3 * N_EXT_STATE
# The actuator model of axis i (control/actuator_model.py), at S_ACT + N_ACT_STATE i:
# what it last sent and measured, the model chosen, the least-squares sums shared by every
# candidate lag, then per candidate j >= 1 its lagged command and its own sums
# (AC_CAND + N_AC_CAND j + AK_*). Untouched while the axis's P_ACT_ON is 0.
S_ACT = S_ANGLE_EST + 3
(
    AC_U_PREV,  # the command sent last
    AC_RATE_PREV,  # the rate measured last
    AC_HAVE,  # 1 once AC_RATE_PREV holds a sample of this flight
    AC_ACTIVE,  # 1 while a model is compensated
    AC_J,  # the candidate compensated
    AC_BETA,  # its feedthrough share β
    AC_TF,  # the lead filter's target
    AC_COUNT,  # samples since the last choice
    AC_SUU,  # forgetting sums of u², u, 1, u·acc, acc, acc²
    AC_SU,
    AC_S1,
    AC_SUY,
    AC_SY,
    AC_SYY,
    AC_DT,  # the sample interval the factors below are for (0: none yet)
    AC_LAM,  # the forgetting factor e^(-dt/forget_s) at AC_DT
    AC_AF,  # the lead filter's factor e^(-dt/tf) at AC_DT
) = range(17)
AC_CAND = 17
# per candidate: T_j, its sums, and its lag's factor a_j = e^(-dt/τ_j) at AC_DT
AK_T, AK_SUT, AK_STT, AK_ST, AK_STY, AK_A = range(6)
N_AC_CAND = 6
N_TAU = 11  # candidate lags 0, 1, ..., 10 x P_ACT_TAU_STEP (0: no lag, u acts at once)
N_ACT_STATE = AC_CAND + N_AC_CAND * N_TAU
N_STATE = S_ACT + 3 * N_ACT_STATE

# Per-axis parameter vector (rows of the (3, N_AXP) matrix).
(
    P_KX0,
    P_KX1,
    P_KR,
    P_PB0,
    P_PB1,
    P_GAMMA,
    P_SIGMA,
    P_LAW,
    P_E0,
    P_DELTA,
    P_THETA_MAX,
    P_EPS,
    P_AM00,
    P_AM01,
    P_AM10,
    P_AM11,
    P_BM0,
    P_BM1,
    P_U_MIN,
    P_U_MAX,
    P_ADAPT_DT_MAX,  # longest interval one adaptation step integrates (0: no limit)
    P_LEAK_IMPLICIT,  # 1: the leakage term of σ-mod/e-mod integrated implicitly
    # The extended law (control/extended_law.py); P_STRUCT 0 is the paper's structure and
    # the rest of this block is then unused.
    P_STRUCT,  # STRUCT_PAPER or STRUCT_EXTENDED
    P_SGN_LAM,  # sign of Λ (known; its size is not)
    P_G_KX0,  # adaptation gains of ΔKx0, ΔKx1, ΔKr and the bias d̂ (Θ̂'s is P_GAMMA)
    P_G_KX1,
    P_G_KR,
    P_G_BIAS,
) = range(28)
# Projection box of each estimate (ΔKx0, ΔKx1, ΔKr, Θ̂, d̂: EXT_ESTIMATES' order).
P_X_LO = 28  # 5 lower bounds
P_X_HI = 33  # 5 upper bounds
# Crossover (rad/s) of the gyro-aided angle estimate: the angle the law sees is the
# integrated rate pulled toward the measured angle at this rate; 0 = the measured angle.
P_ANGLE_K = 38
# The actuator model (control/actuator_model.py): on (1) or off (0), the forgetting time
# of its fit, the lead filter's time constant, the step of its grid of candidate lags.
P_ACT_ON = 39
P_ACT_FORGET_S = 40
P_ACT_TF_S = 41
P_ACT_TAU_STEP = 42
P_ACT_G_LO = 43  # the range a fitted gain g must lie in: the nominal Λ times
P_ACT_G_HI = 44  # mrac.extended.lambda_range (the extended law's prior on Λ)
N_AXP = 45
# Structures (P_STRUCT): the paper's one-parameter law, the full direct MRAC with a bias.
STRUCT_PAPER = 0
STRUCT_EXTENDED = 1
STRUCT_CODES: dict[str, int] = {"paper": STRUCT_PAPER, "extended": STRUCT_EXTENDED}
# Order of the extended law's estimates wherever all five are listed (bounds, diagnostics).
EXT_ESTIMATES = ("dkx0", "dkx1", "dkr", "theta", "bias")
N_EXT = len(EXT_ESTIMATES)

# Altitude PID parameter vector.
A_MASS, A_G, A_KP, A_KI, A_KD, A_I_MIN, A_I_MAX, A_F_MIN, A_F_MAX, A_MIN_COS = range(10)
N_ALTP = 10

# Diagnostics vector: per axis block of N_DA values, then altitude, then flags.
D_E0, D_E1, D_ENORM, D_EPB, D_MU, D_UNOM, D_UAD, D_THETA, D_XM0, D_XM1, D_PHI, D_RATE = range(12)
N_DA = 12
D_ALT_E = 3 * N_DA
D_ALT_I = D_ALT_E + 1
D_F_RAW = D_ALT_E + 2
D_MEAS_BAD = D_ALT_E + 3
N_DIAG = D_ALT_E + 4
