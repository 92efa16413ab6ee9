"""The paper's losses (section "Proposed EHR Loss"), with the choices it leaves open.

Stage 1: L_total = sum over scales s of L1^s + L_EHR^s, L_EHR = 1.0 L_edge + 0.5 L_her.
- Scales: the four outputs (1/4, 1/2, the full-resolution c2f estimate d_init, and the final
  GCFRM disparity). Lower-scale outputs are already in input pixels; each is brought to the
  ground truth's size by bilinear upsampling (half-pixel), so the ground truth keeps its edges
  and every scale is scored on the same pixels.
- Canny edge maps: on the disparity divided by the configured maximum disparity (so 0..1, and
  the thresholds mean the same jump in pixels for every crop), after a 5x5 Gaussian (sigma 1);
  OpenCV's unnormalised Sobel kernels and the L2 magnitude, non-maximum suppression along the
  gradient direction quantised to 0/45/90/135 degrees, then thresholds (0.1, 0.3) with
  hysteresis (weak pixels 8-connected to a strong one are kept). A step of j pixels has a
  magnitude of 2.59 j / max_disp, so at max_disp 192 a jump of 7.4 px is a weak edge and one of
  22 px a strong one. E_pred is computed from the detached prediction.
- L_edge = sum(E_gt |e|) / (1 + sum E_gt) + 0.1 sum(E_pred |e|) / (1 + sum E_pred), sums over the
  batch's valid pixels.
- L_her: the mean of the largest 7% of |e| over the batch's valid pixels (at least one pixel).
  The selection is a detached index; the gradient flows through the selected errors only.
- L1^s: the mean |e| over valid pixels.
Valid pixels: finite ground truth in [0, max_disp).

Cost-volume warm-up (not in the paper; docs/training.md says why): the cross-entropy of the raw
1/4 volume (eq. 1, softmax over hypotheses) against the ground-truth hypothesis, the ground truth
taken at every fourth pixel (nearest) and divided by 4, rounded. Pixels whose hypothesis falls
outside the volume, or whose ground truth is invalid, are left out.

Stage 2: SmoothL1(D_base - D_gt) + sum_j 0.9^(n-j) |D_j - D_gt|_1, D_base the final output, D_j
the per-scale outputs in order 1/4, 1/2, d_init (n = 3), each the mean over valid pixels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

CANNY_LOW, CANNY_HIGH = 0.1, 0.3
EDGE_WEIGHTS = (1.0, 0.1)
TOP_PERCENT = 7
LAMBDA_EDGE, LAMBDA_HER = 1.0, 0.5
STAGE2_GAMMA = 0.9
SCALES = ("disparity_quarter", "disparity_half", "disparity_init", "disparity")


def _gaussian(x: torch.Tensor, size: int = 5, sigma: float = 1.0) -> torch.Tensor:
    r = torch.arange(size, dtype=x.dtype, device=x.device) - size // 2
    k = torch.exp(-(r**2) / (2 * sigma**2))
    k = k / k.sum()
    x = F.pad(x, (size // 2,) * 4, mode="replicate")
    x = F.conv2d(x, k.view(1, 1, 1, -1))
    return F.conv2d(x, k.view(1, 1, -1, 1))


def canny(x: torch.Tensor, low: float = CANNY_LOW, high: float = CANNY_HIGH) -> torch.Tensor:
    """Binary edge map [N, 1, H, W] (float 0/1) of a single-channel image [N, 1, H, W]."""
    with torch.no_grad():
        x = _gaussian(x)
        sobel = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], dtype=x.dtype, device=x.device)
        p = F.pad(x, (1, 1, 1, 1), mode="replicate")
        gx = F.conv2d(p, sobel.view(1, 1, 3, 3))
        gy = F.conv2d(p, sobel.t().reshape(1, 1, 3, 3))
        mag = torch.sqrt(gx**2 + gy**2)
        # the neighbour pair along the gradient: 0 (horizontal), 45, 90, 135 degrees
        angle = torch.rad2deg(torch.atan2(gy, gx)) % 180
        sector = (((angle + 22.5) // 45) % 4).long()
        mp = F.pad(mag, (1, 1, 1, 1))
        h, w = mag.shape[-2:]

        def at(dy, dx):
            return mp[..., 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]

        offsets = [((0, 1), (0, -1)), ((1, 1), (-1, -1)), ((1, 0), (-1, 0)), ((1, -1), (-1, 1))]
        keep = torch.zeros_like(mag, dtype=torch.bool)
        for s, (a, b) in enumerate(offsets):
            local_max = (mag > at(*a)) & (mag >= at(*b))  # ties go to the second pixel
            keep |= (sector == s) & local_max
        thin = torch.where(keep, mag, torch.zeros_like(mag))
        strong = thin >= high
        weak = thin >= low
        edges = strong
        for _ in range(h + w):  # hysteresis: grow the strong set through weak pixels
            grown = weak & (F.max_pool2d(edges.float(), 3, stride=1, padding=1) > 0)
            if torch.equal(grown, edges):
                break
            edges = grown
        return edges.to(x.dtype)


def valid_mask(gt: torch.Tensor, max_disp: float) -> torch.Tensor:
    return torch.isfinite(gt) & (gt >= 0) & (gt < max_disp)


def to_full_size(pred: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    if pred.shape[-2:] == like.shape[-2:]:
        return pred
    return F.interpolate(pred, size=like.shape[-2:], mode="bilinear", align_corners=False)


def edge_loss(pred, gt, valid, max_disp):
    err = (pred - gt).abs()
    safe_gt = torch.where(valid, gt, torch.zeros_like(gt))
    total = pred.new_zeros(())
    for weight, source in zip(EDGE_WEIGHTS, (safe_gt, pred.detach()), strict=True):
        e = canny(source / max_disp) * valid
        total = total + weight * (e * err).sum() / (1 + e.sum())
    return total


def high_error_loss(pred, gt, valid, percent=TOP_PERCENT):
    err = (pred - gt).abs()[valid]
    k = max(1, -(-percent * err.numel() // 100))  # ceil in integers: 7% of 100 is 7, not 8
    index = torch.topk(err.detach(), k).indices  # the mask is detached; gradients reach the k errors
    return err[index].mean()


def ehr_loss(pred, gt, valid, max_disp):
    return LAMBDA_EDGE * edge_loss(pred, gt, valid, max_disp) + LAMBDA_HER * high_error_loss(pred, gt, valid)


def stage1_loss(outputs: dict, gt: torch.Tensor, max_disp: float) -> tuple[torch.Tensor, dict]:
    """L_total and its parts per scale (floats, for the log)."""
    valid = valid_mask(gt, max_disp)
    total, parts = gt.new_zeros(()), {}
    for name in SCALES:
        pred = to_full_size(outputs[name], gt)
        l1 = (pred - gt).abs()[valid].mean()
        ehr = ehr_loss(pred, gt, valid, max_disp)
        total = total + l1 + ehr
        parts[f"{name}.l1"], parts[f"{name}.ehr"] = l1.item(), ehr.item()
    return total, parts


def stage2_loss(outputs: dict, gt: torch.Tensor, max_disp: float) -> tuple[torch.Tensor, dict]:
    valid = valid_mask(gt, max_disp)
    base = F.smooth_l1_loss(outputs["disparity"][valid], gt[valid])
    total, parts = base, {"disparity.smooth_l1": base.item()}
    scales = SCALES[:-1]
    for j, name in enumerate(scales, start=1):
        l1 = (to_full_size(outputs[name], gt) - gt).abs()[valid].mean()
        total = total + STAGE2_GAMMA ** (len(scales) - j) * l1
        parts[f"{name}.l1"] = l1.item()
    return total, parts


def truth_in_hypotheses(cv: torch.Tensor, gt: torch.Tensor, step: float) -> torch.Tensor:
    """gt [N, 1, H, W] at the volume's size (nearest), in hypotheses `step` px apart."""
    return F.interpolate(gt, size=cv.shape[-2:], mode="nearest") / step


def valid_mean(ce: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The mean of `ce` over the valid positions (0 where there are none)."""
    return (ce * valid).sum() / valid.sum().clamp(min=1)


def fine_volume_loss(cv: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the finest volume [N, D, H', W'] (1 px a hypothesis; H' the crop's
    height, or half of it with `refine_scale` 2) against gt [N, 1, H, W], the target shared
    between the two hypotheses either side of the truth in proportion to its nearness. Unlike
    an L1 on d_init, it is lowest only with all the mass at the truth: a second peak, or the
    first largest hypothesis on the wrong side of a depth edge, costs what its mass costs."""
    hypotheses = cv.shape[1]
    g = truth_in_hypotheses(cv, gt, 1.0)
    valid = torch.isfinite(g) & (g >= 0) & (g <= hypotheses - 1)
    g = torch.where(valid, g, torch.zeros_like(g))
    low = g.floor().clamp(max=hypotheses - 2)
    frac = g - low
    logp = cv.float().log_softmax(1)
    low = low.long()
    ce = -((1 - frac) * logp.gather(1, low) + frac * logp.gather(1, low + 1))
    return valid_mean(ce, valid)


def cost_volume_loss(cv: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the 1/4 volume [N, D/4, H/4, W/4] against gt [N, 1, H, W]."""
    hypotheses = cv.shape[1]
    g = truth_in_hypotheses(cv, gt, 4.0)[:, 0]
    valid = torch.isfinite(g) & (g > -0.5) & (g < hypotheses - 0.5)
    target = torch.where(valid, g, torch.zeros_like(g)).round().long()
    ce = F.cross_entropy(cv, target, reduction="none")
    return valid_mean(ce, valid)
