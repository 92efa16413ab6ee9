"""The paper's losses (graphs/phasornet/python/phasornet/training/losses.py) on constructed cases whose
values are known by hand: an edge map, a top-k set, the per-scale sums. Losses are float32 on
small sums: 1e-5 relative covers their rounding."""

import math

import pytest
import torch
from phasornet.training import losses as L

MAX_DISP = 192.0


def step(jump_px, h=16, w=16, at=8):
    x = torch.zeros(1, 1, h, w)
    x[..., at:] = jump_px
    return x


def test_canny_marks_a_strong_step_with_one_column():
    # a jump of 23 px at max_disp 192: magnitude 2.59 * 23/192 = 0.31 >= 0.3, a strong edge
    e = L.canny(step(23) / MAX_DISP)[0, 0]
    assert e.sum() == 16
    assert (e.sum(0) > 0).nonzero().flatten().tolist() in ([7], [8])


def test_canny_drops_weak_edges_unless_connected_to_a_strong_one():
    # 10 px (0.135: weak) alone is dropped, and 5 px (0.067) is below the low threshold
    assert L.canny(step(10) / MAX_DISP).sum() == 0
    assert L.canny(step(5) / MAX_DISP).sum() == 0
    # one boundary whose jump grows from 10 px (bottom row, weak) to 30 px (top row, strong):
    # hysteresis keeps the weak rows because they connect to the strong ones
    x = torch.zeros(1, 1, 32, 16)
    x[..., 8:] = torch.linspace(30, 10, 32).view(32, 1)

    def rows(edges):
        return int((edges[0, 0].sum(1) > 0).sum())

    assert rows(L.canny(x / MAX_DISP)) == 32
    assert rows(L.canny(x / MAX_DISP, low=L.CANNY_HIGH)) < 24  # the strong rows alone
    # and a weak-only step with no strong pixel anywhere stays empty
    assert L.canny(step(10, h=32) / MAX_DISP).sum() == 0


def test_canny_thresholds_are_the_papers():
    assert (L.CANNY_LOW, L.CANNY_HIGH) == (0.1, 0.3)
    # raising the jump across the high threshold's 22.3 px turns the edge on
    assert L.canny(step(22) / MAX_DISP).sum() == 0
    assert L.canny(step(23) / MAX_DISP).sum() > 0


def test_high_error_loss_is_the_mean_of_the_top_seven_percent():
    gt = torch.zeros(1, 1, 10, 10)
    errors = torch.arange(1, 101, dtype=torch.float32).view(1, 1, 10, 10)
    perm = torch.randperm(100, generator=torch.Generator().manual_seed(1))
    pred = errors.flatten()[perm].view(1, 1, 10, 10).requires_grad_()
    valid = torch.ones_like(gt, dtype=torch.bool)
    loss = L.high_error_loss(pred, gt, valid)
    assert loss.item() == pytest.approx(sum(range(94, 101)) / 7, rel=1e-6)  # 7 of 100 pixels
    loss.backward()
    # the detached selection: gradient 1/7 on exactly the seven largest errors, zero elsewhere
    g = pred.grad.flatten()
    top = pred.detach().flatten() >= 94
    assert torch.allclose(g[top], torch.full((7,), 1 / 7))
    assert torch.all(g[~top] == 0)


def test_high_error_loss_ignores_invalid_pixels():
    gt = torch.zeros(1, 1, 10, 10)
    pred = torch.arange(100, dtype=torch.float32).view(1, 1, 10, 10)
    valid = pred < 50  # 50 valid pixels, errors 0..49: top ceil(3.5) = 4 are 46..49
    assert L.high_error_loss(pred, gt, valid).item() == pytest.approx((46 + 47 + 48 + 49) / 4)


def test_edge_loss_weights_errors_on_both_edge_maps():
    gt = step(40, h=32, w=32, at=16)
    c = 2.0
    pred = gt + c  # same edges, error c everywhere
    valid = torch.ones_like(gt, dtype=torch.bool)
    n = L.canny(gt / MAX_DISP).sum().item()
    assert n == 32
    expected = c * n / (1 + n) * (1.0 + 0.1)
    assert L.edge_loss(pred, gt, valid, MAX_DISP).item() == pytest.approx(expected, rel=1e-5)
    # errors off the edges do not count: error only in a far column
    off = gt.clone()
    off[..., 2] += 5
    assert L.edge_loss(off, gt, valid, MAX_DISP).item() == pytest.approx(0.0, abs=1e-6)


def test_stage1_sums_l1_and_ehr_over_the_four_scales():
    gt = step(40, h=32, w=32, at=16)
    c = 3.0
    full = gt + c
    outputs = {
        "disparity": full,
        "disparity_init": full,
        # lower scales are upsampled to the ground truth: a constant stays a constant
        "disparity_half": torch.full((1, 1, 16, 16), 20.0 + c),
        "disparity_quarter": torch.full((1, 1, 8, 8), 20.0 + c),
    }
    total, parts = L.stage1_loss(outputs, gt, MAX_DISP)
    n = 32
    edge_full = c * n / (1 + n) * 1.1
    per_full = c + 1.0 * edge_full + 0.5 * c
    assert parts["disparity.l1"] == pytest.approx(c)
    assert parts["disparity.ehr"] == pytest.approx(edge_full + 0.5 * c, rel=1e-5)
    # the constant 23: |23 - 0| on the left half, |23 - 40| on the right: mean 20, top 7% are 23
    assert parts["disparity_half.l1"] == pytest.approx(20.0, rel=1e-6)
    assert total.item() == pytest.approx(sum(parts.values()), rel=1e-5)
    assert parts["disparity.l1"] + parts["disparity.ehr"] == pytest.approx(per_full, rel=1e-5)


def test_invalid_ground_truth_is_left_out():
    gt = torch.full((1, 1, 8, 8), 10.0)
    gt[..., 0, :] = math.inf
    gt[..., 1, :] = 500.0  # beyond max_disp
    pred = torch.full_like(gt, 12.0)
    outputs = {k: pred for k in L.SCALES}
    _, parts = L.stage1_loss(outputs, gt, MAX_DISP)
    assert parts["disparity.l1"] == pytest.approx(2.0)


def test_stage2_is_smooth_l1_plus_discounted_scales():
    gt = torch.zeros(1, 1, 8, 8)
    outputs = {
        "disparity": gt + 0.5,
        "disparity_init": gt + 1.0,
        "disparity_half": torch.full((1, 1, 4, 4), 2.0),
        "disparity_quarter": torch.full((1, 1, 2, 2), 4.0),
    }
    total, parts = L.stage2_loss(outputs, gt, MAX_DISP)
    # SmoothL1(0.5) = 0.5 * 0.5^2 = 0.125; then 0.9^2 * 4 + 0.9 * 2 + 1 * 1
    assert total.item() == pytest.approx(0.125 + 0.81 * 4 + 0.9 * 2 + 1.0, rel=1e-6)


def test_cost_volume_loss_is_the_cross_entropy_at_the_true_hypothesis():
    # ground truth 8 px everywhere is hypothesis 2 at 1/4; one pixel is invalid (inf) and one
    # lies beyond the volume (200 px, hypothesis 50 of 12): both are left out
    torch.manual_seed(0)
    cv = torch.randn(1, 12, 4, 4)
    gt = torch.full((1, 1, 16, 16), 8.0)
    gt[..., 0, 0] = float("inf")
    gt[..., 4, 4] = 200.0
    logp = cv.log_softmax(1)[0, 2]
    keep = torch.ones(4, 4, dtype=torch.bool)
    keep[0, 0] = keep[1, 1] = False
    want = -logp[keep].mean()
    assert torch.allclose(L.cost_volume_loss(cv, gt), want, atol=1e-6)
    # 9.9 px is hypothesis 2.475, rounded to 2: the same loss; 10.1 px rounds to 3
    assert torch.allclose(L.cost_volume_loss(cv, torch.where(gt == 8.0, 9.9, gt)), want, atol=1e-6)
    other = -cv.log_softmax(1)[0, 3][keep].mean()
    assert torch.allclose(L.cost_volume_loss(cv, torch.where(gt == 8.0, 10.1, gt)), other, atol=1e-6)


def test_fine_volume_loss_shares_the_target_between_the_hypotheses_either_side():
    # 3.25 px is 3/4 on hypothesis 3 and 1/4 on 4, 6.75 px 1/4 on 6 and 3/4 on 7; 9.0 is the
    # last hypothesis, all of it on 9; inf, -1 and 9.5 (beyond the last hypothesis) are left out
    torch.manual_seed(0)
    cv = torch.randn(1, 10, 4, 4)
    gt = torch.full((1, 1, 4, 4), 3.25)
    gt[..., 0, 1], gt[..., 3, 3] = 9.0, 6.75
    gt[..., 0, 0], gt[..., 1, 1], gt[..., 2, 2] = float("inf"), -1.0, 9.5
    logp = cv.log_softmax(1)[0]
    terms = -(0.75 * logp[3] + 0.25 * logp[4])
    terms[0, 1] = -logp[9, 0, 1]
    terms[3, 3] = -(0.25 * logp[6, 3, 3] + 0.75 * logp[7, 3, 3])
    keep = torch.ones(4, 4, dtype=torch.bool)
    keep[0, 0] = keep[1, 1] = keep[2, 2] = False
    want = terms[keep].mean()
    assert torch.allclose(L.fine_volume_loss(cv, gt), want, atol=1e-6)
    # a ground truth at twice the volume's size (refine_scale 2) is sampled at the nearest pixel
    big = gt.repeat_interleave(2, -1).repeat_interleave(2, -2)
    assert torch.allclose(L.fine_volume_loss(cv, big), want, atol=1e-6)


def test_fine_volume_loss_costs_a_second_peak_that_the_window_would_hide():
    # one peak at the truth (hypothesis 5) against the same peak plus a larger one at 15: the
    # windowed d_init of the second is 15 px off, and its cross-entropy is the higher
    cv = torch.full((1, 20, 1, 1), -10.0)
    cv[0, 5] = 5.0
    two = cv.clone()
    two[0, 15] = 6.0
    gt = torch.full((1, 1, 1, 1), 5.0)
    assert L.fine_volume_loss(two, gt) > L.fine_volume_loss(cv, gt) + 1.0
