"""The seeds' published figures, as printed, for the columns labelled 'theirs' in the report.

Seed 1: the FNO / FADA / CNN paper (EFORT QH165, KUKA KR20, FANUC LR Mate 200iD, Yaskawa
GP7). Seed 2: the FNO_FFNN paper (UR5). Seed 2's tables did not survive in the text we hold;
its figures below are the ones its text states. These are claims on their robots, not ours."""

from __future__ import annotations

SEED1 = "seed 1"
SEED2 = "seed 2"

# Seed 1 Table 2: predicted load (kg) per model at each theoretical load.
SEED1_TABLE2_LOADS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
SEED1_TABLE2 = {
    "ts": (-0.1103, 0.4779, 0.9607, 1.4959, 2.0111, 2.5517, 3.0765, 3.6900, 4.2163),
    "fno": (0.0145, 0.5258, 1.0046, 1.4633, 1.9587, 2.5894, 3.0814, 3.6625, 4.2035),
    "fcn": (-0.0464, 0.4842, 0.9696, 1.4324, 1.9315, 2.5930, 3.1101, 3.6934, 4.1438),
    "ffnn": (-0.1228, 0.4696, 0.9528, 1.4527, 1.9783, 2.5568, 3.0422, 3.6488, 4.1808),
    "pinn": (-0.0418, 0.4692, 0.9239, 1.3934, 1.8375, 2.5229, 3.0153, 3.6250, 4.1464),
    "fada_fno": (-0.0461, 0.4799, 0.9875, 1.4922, 2.0044, 2.5102, 3.0150, 3.6053, 4.1203),
}
# Seed 1 Tables 3 and 4: RMSE (kg), MAE (kg), largest relative error (%, at the load named), r.
SEED1_TABLE3 = {
    "ts": (0.218, 0.189, "5.72 (0.5 kg)", ">0.800"),
    "fno": (0.097, 0.082, "12.02 (0 kg)", "0.756"),
    "fcn": (0.201, 0.173, "14.83 (0 kg)", "0.723"),
    "ffnn": (0.231, 0.21, "112.51 (0 kg)", "0.624"),
    "pinn": (0.126, 0.104, "9.75 (1.0 kg)", "0.456"),
    "fada_fno": (0.038, 0.031, "3.25 (4.0 kg)", "0.320"),
}
SEED1_TABLE4 = {
    "fno": SEED1_TABLE3["fno"],
    "fada_fno": SEED1_TABLE3["fada_fno"],
    "fada_fno_cnn": (0.024, 0.019, "2.82 (0 kg)", "0.305"),
}
# Seed 1 Table 5: largest relative error before / after compensation (%), time before / after (ms).
SEED1_TABLE5 = {
    "kuka_kr20": {"fno": (8.92, 6.31, 10.8, 11.2), "fcn": (12.15, 9.67, 17.2, 18.0), "ffnn": (7.83, 5.94, 12.7, 13.8),
                  "pinn": (5.46, 3.82, 10.9, 11.6), "fada_fno_cnn": (4.25, 2.97, 11.1, 13.2)},
    "fanuc_lrmate200id": {"fno": (9.74, 7.02, 8.2, 9.1), "fcn": (14.30, 10.85, 14.7, 15.5),
                          "ffnn": (6.55, 4.78, 10.2, 11.2), "pinn": (4.89, 3.41, 8.3, 9.2),
                          "fada_fno_cnn": (3.68, 2.51, 8.5, 9.4)},
    "yaskawa_gp7": {"fno": (8.15, 6.20, 8.7, 9.6), "fcn": (13.42, 10.13, 14.9, 15.8), "ffnn": (7.21, 5.36, 10.5, 11.5),
                    "pinn": (5.02, 3.58, 8.7, 9.5), "fada_fno_cnn": (3.85, 2.63, 8.8, 9.9)},
}
# Seed 1 Table 6: largest relative error (%) in the dynamic scenarios on the KR20.
SEED1_TABLE6 = {
    "picking": {"fno": 6.95, "fcn": 10.23, "ffnn": 6.05, "pinn": 4.85, "fada_fno_cnn": 3.02},
    "welding": {"fno": 7.25, "fcn": 11.27, "ffnn": 5.68, "pinn": 3.92, "fada_fno_cnn": 3.49},
    "polishing": {"fno": 7.07, "fcn": 9.25, "ffnn": 5.82, "pinn": 4.21, "fada_fno_cnn": 3.15},
}
# Seed 1 Fig. 13 (text): relative error on the held-out 20 % of loads 0-4.5 kg.
SEED1_GENERALISATION = {"fada_fno_cnn": 4.24, "fno": 7.25}
# Seed 1 Fig. 9 (text): TS and GP relative errors at 0.5 and 4 kg on the QH165.
SEED1_FIG9 = {"ts": {0.5: -5.72, 4.0: 3.22}, "gp": {0.5: 2.95, 4.0: 8.14}}

# Seed 2, from its text: mean relative error (%) of FNO_FFNN by signal set (Fig. 11).
SEED2_SIGNAL_SETS = {"3": 13.83, "6": 5.06, "9": 0.90}
# Seed 2 Fig. 16 (text): mean absolute error over the unseen loads (kg), FNO_FFNN and with a variable K;
# the variable K keeps the relative error under 3 % above 0.5 kg.
SEED2_UNSEEN_MAE = {"fno_ffnn": 0.038, "fno_ffnn_vk": 0.023}
SEED2_VK_MAX_REL_ABOVE_05 = 3.0
# Seed 2 Table 4 (text): prediction time of one load under 2 ms for every sample size, about
# 3000 times faster than the dynamics-based methods.
SEED2_PREDICT_MS = 2.0
SEED2_SPEEDUP = 3000.0
