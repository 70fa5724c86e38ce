"""Numbers printed in the thesis (provenance: stated), in SI units.

Riek, S. (1996). A Model of Selected Human Forearm Muscles: Estimation, Scaling and
Application. PhD thesis, Simon Fraser University. Section numbers refer to the thesis
(see ``shared/THESIS-DIGEST.md`` of the project for the reading of garbled passages).
Values derived from these live where they are used, with their formula; lost values
are chosen in :mod:`forearm_sim.muscle.reconstruction`.
"""

import math

# --- FPL, chapter 2 -------------------------------------------------------------------
FPL_MAX_ISOMETRIC_FORCE = 161.3  # N (1.39 N m / 8.6 mm), ch.2 §3.1
FPL_SPECIFIC_TENSION = 51.4e4  # Pa (51.4 N/cm^2), ch.2 §3.1
FPL_PENNATION = math.radians(7.0)  # rad, table 2.1 (Lieber 1992)
FPL_FIBER_TO_MUSCLE = 0.24  # fibre : muscle length, table 2.1 (Lieber)
FPL_HILL_A = 140.0  # N, ch.2 §3.3
FPL_HILL_B = 0.30  # m/s, ch.2 §3.3
ECCENTRIC_SATURATION = 1.72  # Ps / Po, ch.2 §3.3
# SECf: Force = Po * (17.32 + 157.82 act^0.399) * stretch[m], ch.2 §3.5, fig. 2.9.
SECF_PASSIVE_PER_PO = 17.32  # 1/m
SECF_GAIN_PER_PO = 157.82  # 1/m
SECF_ACTIVATION_EXPONENT = 0.399
FPL_TENDON_LENGTH = 0.1317  # m, MRI, ch.2 §3.4
FPL_TENDON_CSA = 8.42e-6  # m^2, MRI, ch.2 §3.4
# Rack & Ross (1984) FPL tendon: stiffness k = 39.06 F^p - 39.06 (k in N/mm, F in N)
# for a tendon 100 mm long with 9.1 mm^2 CSA, ch.2 §3.4, fig. 2.4.
RACK_ROSS_COEFFICIENT = 39.06e3  # N/m (39.06 N/mm)
RACK_ROSS_LENGTH = 0.100  # m
RACK_ROSS_CSA = 9.1e-6  # m^2
FPL_IP_MOMENT_ARM = 8.6e-3  # m, constant (MRI), ch.2 §3.1
FPL_RESTING_LENGTH_RATIO = 1.01  # L/Lo at 0.52 rad, on the joint-angle length axis, ch.2 §3.2
FPL_OPTIMAL_ANGLE = 0.52  # rad of IP flexion: rest angle and angle of maximal torque, ch.2 §3.2
FL_FORCE_AT_LONGEST = 0.64  # Po, at 0 deg IP flexion, ch.2 §3.2
FL_FORCE_AT_SHORTEST = 0.65  # Po, at 60 deg IP flexion, ch.2 §3.2
FL_LONGEST_ANGLE = 0.0  # rad
FL_SHORTEST_ANGLE = math.radians(60.0)  # rad
PASSIVE_SERIES_STIFFNESS = 2.79e3  # N/m (2.79 N/mm), ch.2 §3.5
# Fig. 2.6: recovered SECf stiffness k = slope F + intercept (k in N/mm, F in N) for the
# 3, 5 and 10 deg rotations (0.4, 0.67, 1.4 % length change), ch.2 §3.5.
FIG2_6_SECF_LINES = {3.0: (0.274, 5.666), 5.0: (0.210, 3.110), 10.0: (0.072, 5.478)}
DISTAL_PHALANX_INERTIA = 7.5e-7  # kg m^2 (7.5 g cm^2), ch.2

# --- Activation (Pandy et al. 1992 form) ------------------------------------------------
METHODS_TAU_RISE = 0.045  # s, ch.3 §2.2
METHODS_TAU_FALL = 0.090  # s, ch.3 §2.2
METHODS_DELAY = 0.050  # s, ch.3 §2.2
ISOMETRIC_TAU_RISE = 0.030  # s, ch.3 §3.3
ISOMETRIC_TAU_FALL = 0.180  # s, ch.3 §3.3

# --- ECRB, chapter 3 ------------------------------------------------------------------
ECRB_MAX_ISOMETRIC_FORCE = 199.4  # N, ch.3 §3.2
ECRB_PCSA_RATIO = 1.24  # ECRB : FPL, ch.3 §3.2 (rounded; 199.4 / 161.3 = 1.236)
ECRB_FIBER_RATIO = 2.91  # ECRB : FPL fibre length, ch.3 §3.2
ECRB_OPTIMAL_FIBER_LENGTH = 0.0786  # m (7.86 cm), table 3.1
ECRB_HILL_A = 173.6  # N, ch.3 §3.2
ECRB_HILL_B = 0.873  # m/s, ch.3 §3.2
ECRB_FIBER_TO_MUSCLE = 0.38  # ch.3 §3.1 (Lieber et al.)
ECRB_MOMENT_ARM_RATIO = 1.28  # extension : radial deviation, ch.3 §3.4

# --- Loads and protocols ----------------------------------------------------------------
LOAD_BAR_RADIUS = 0.07  # m, ch.3 §2.5.2
EXTENSION_TRANSDUCER_DISTANCE = 0.055  # m from the wrist axis, on the dorsum, ch.3 §2.5.3
DEVIATION_TRANSDUCER_DISTANCE = 0.067  # m from the wrist axis, on the radial side, ch.3 §2.5.3
LOAD_MASSES = {"small": 0.050, "medium": 0.100, "large": 0.200}  # kg
EMG_LOWPASS_HZ = 3.0  # Hz, 2nd-order dual-pass Butterworth, ch.3 §2.5.1
EMG_SAMPLE_RATE = 2000.0  # Hz
