"""Metrics: each one measures what its definition says, on hand-built sequences."""
import numpy as np
import pytest

from facepolicy.evaluate import metrics as M

LIP = np.array([0, 1])
UPPER = np.array([2, 3])


def seq(t=10, v=4):
    return np.zeros((t, v, 3), np.float32)


def test_mve_and_ufve_are_mean_l2_errors():
    gt = seq()
    pred = seq()
    pred[:, :, 0] = 0.003  # every vertex 3 mm off
    assert M.mve(pred, gt) == pytest.approx(0.003)
    pred[:, 2, :] = [0.0, 0.004, 0.0]  # upper vertex 2: 4 mm, vertex 3 still 3 mm
    assert M.ufve(pred, gt, UPPER) == pytest.approx(0.0035)


def test_lve_takes_the_worst_lip_vertex_per_frame():
    gt = seq()
    pred = seq()
    pred[:5, 0, 1] = 0.002  # frames 0-4: lip vertex 0 is 2 mm off
    pred[:5, 1, 1] = 0.001  # and lip vertex 1 only 1 mm: the max is what counts
    pred[:, 3, 1] = 0.05  # a huge upper-face error does not enter LVE
    assert M.lve(pred, gt, LIP) == pytest.approx(0.5 * 0.002**2)


def test_fdd_compares_upper_face_motion_variability():
    template = np.zeros((4, 3), np.float32)
    t = np.arange(40)
    gt = seq(40)
    gt[:, 2, 1] = 0.004 * np.sin(t / 3)  # moving brows
    still = seq(40)
    assert M.fdd(gt, gt, template, UPPER) == 0.0
    assert M.fdd(still, gt, template, UPPER) > 0  # a frozen upper face under-moves
    assert M.fdd(2 * gt, gt, template, UPPER) < 0  # exaggerated motion over-moves
    # Lip motion does not affect the upper-face measure.
    lips = gt.copy()
    lips[:, 0, 1] = 0.01 * np.sin(t)
    assert M.fdd(lips, gt, template, UPPER) == pytest.approx(0.0)


def test_lip_jerk_is_zero_for_constant_velocity_and_positive_for_jitter():
    fps = 30.0
    x = seq(20)
    x[:, LIP, 0] = (np.arange(20) * 1e-3)[:, None]
    assert M.lip_jerk(x, LIP, fps) == pytest.approx(0.0, abs=1e-4)  # float32 rounding only
    x[::2, LIP, 0] += 1e-4
    assert M.lip_jerk(x, LIP, fps) > 1.0


def test_aggregate_reports_absolute_and_signed_fdd():
    per = [{"mve": 1.0, "lve": 2.0, "ufve": 0.5, "fdd": 0.2, "lip_jerk": 3.0},
           {"mve": 3.0, "lve": 4.0, "ufve": 1.5, "fdd": -0.4, "lip_jerk": 5.0}]
    agg = M.aggregate(per)
    assert agg["mve"] == 2.0 and agg["fdd"] == pytest.approx(0.3) and agg["fdd_signed"] == pytest.approx(-0.1)


def test_bad_shapes_and_nan_are_refused():
    with pytest.raises(ValueError, match="must both be"):
        M.mve(seq(5), seq(6))
    bad = seq()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        M.mve(bad, seq())
