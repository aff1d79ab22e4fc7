"""Actions: scaled frame-to-frame vertex displacements (paper eq. 3-5) and their exact inverse
(eq. 7-8), with the anchoring leak; docs/model-contract.md §4 gives the maths and why Newton's
method started at r0 = s converges without overshooting. The numpy functions are the reference
the browser copies; the torch functions are the same maths, differentiable, for the losses."""
from __future__ import annotations

import math

import numpy as np

NEWTON_MAX_ITERATIONS = 60
NEWTON_TOLERANCE = 1e-13  # relative step size at which the iteration stops


class ActionDomainError(ValueError):
    """An action's magnitude lies outside the range of r -> eps r exp(-beta r^2)."""


def max_scaled_norm(beta: float) -> float:
    """Largest s = ||a|| / eps that has a preimage: g(1/sqrt(2 beta)) = e^{-1/2} / sqrt(2 beta)."""
    return math.exp(-0.5) / math.sqrt(2.0 * beta)


def solve_norm(s: np.ndarray, beta: float) -> np.ndarray:
    """r >= 0 with r * exp(-beta r^2) = s, for s in [0, max_scaled_norm(beta)] (float64, elementwise).
    Inputs at or above the maximum return r = 1/sqrt(2 beta)."""
    s = np.asarray(s, dtype=np.float64)
    r_max = 1.0 / math.sqrt(2.0 * beta)
    s_cap = max_scaled_norm(beta)
    r = np.minimum(s, r_max)
    at_edge = s >= s_cap
    for _ in range(NEWTON_MAX_ITERATIONS):
        e = np.exp(-beta * r * r)
        slope = e * (1.0 - 2.0 * beta * r * r)
        step = np.where(at_edge | (slope <= 0), 0.0, (r * e - s) / np.where(slope > 0, slope, 1.0))
        r = np.minimum(r - step, r_max)
        if np.all(np.abs(step) <= NEWTON_TOLERANCE * np.maximum(r, 1e-300)):
            break
    return np.where(at_edge, r_max, r)


def frame_norms(x: np.ndarray) -> np.ndarray:
    """Frobenius norm of each frame: (..., V, 3) -> (...,) in float64."""
    x = np.asarray(x, dtype=np.float64)
    return np.sqrt(np.sum(x * x, axis=(-2, -1)))


def scale(displacement: np.ndarray, eps: float, beta: float) -> np.ndarray:
    """D (..., V, 3) -> a = eps exp(-beta ||D||^2) D (float32). A frame with ||D|| >= 1/sqrt(2 beta)
    lies past the maximum of the scaling, where two displacements share one action: refused."""
    r = frame_norms(displacement)
    r_max = 1.0 / math.sqrt(2.0 * beta)
    if np.any(r >= r_max):
        first = tuple(int(i) for i in np.argwhere(r >= r_max)[0])
        raise ActionDomainError(
            f"displacement at index {first} has ||D|| = {float(r[first]):.6g}, not below 1/sqrt(2 beta) = "
            f"{r_max:.6g} (beta={beta}); the scaling is not invertible there: use a smaller beta for data "
            "in these units")
    factor = eps * np.exp(-beta * r * r)
    return (np.asarray(displacement, np.float64) * factor[..., None, None]).astype(np.float32)


def unscale(actions: np.ndarray, eps: float, beta: float, strict: bool = True) -> np.ndarray:
    """Exact inverse G of `scale`: a (..., V, 3) -> D (float32). strict=True raises
    ActionDomainError for an action with no preimage; strict=False clamps it to the maximum."""
    a = np.asarray(actions, dtype=np.float64)
    s = frame_norms(a) / eps
    if strict:
        bad = s > max_scaled_norm(beta)
        if np.any(bad):
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ActionDomainError(
                f"action at index {first} has ||a||/eps = {float(s[first]):.6g}, above the largest value "
                f"{max_scaled_norm(beta):.6g} that r*exp(-beta r^2) reaches (beta={beta}); it has no inverse")
    r = solve_norm(s, beta)
    factor = eps * np.exp(-beta * r * r)
    return (a / factor[..., None, None]).astype(np.float32)


def displacements(vertices: np.ndarray, template: np.ndarray, leak: float) -> np.ndarray:
    """States x^0..x^N (N+1, V, 3) -> D^0..D^{N-1} (N, V, 3), with the leak term."""
    x = np.asarray(vertices, np.float64)
    t = np.asarray(template, np.float64)
    return (x[1:] - x[:-1] + leak * (x[:-1] - t)).astype(np.float32)


def actions_from_vertices(vertices: np.ndarray, template: np.ndarray, eps: float, beta: float,
                          leak: float) -> np.ndarray:
    """States (N+1, V, 3) -> actions (N, V, 3)."""
    return scale(displacements(vertices, template, leak), eps, beta)


def accumulate(start: np.ndarray, actions: np.ndarray, template: np.ndarray, eps: float, beta: float,
               leak: float, strict: bool = True) -> np.ndarray:
    """Apply actions (N, V, 3) one frame at a time from state `start` (V, 3): the N next states."""
    d = unscale(actions, eps, beta, strict=strict)
    t = np.asarray(template, np.float32)
    x = np.asarray(start, np.float32)
    out = np.empty_like(d)
    for n in range(d.shape[0]):
        x = t + np.float32(1.0 - leak) * (x - t) + d[n]
        out[n] = x
    return out


# ----------------------------------------------------------------------------------------------
# torch: the same maps, differentiable, batched over leading dimensions.

def scale_torch(displacement, eps: float, beta: float):
    import torch

    r2 = torch.sum(displacement * displacement, dim=(-2, -1), keepdim=True)
    return eps * torch.exp(-beta * r2) * displacement


def unscale_torch(actions, eps: float, beta: float):
    """Differentiable G. The norm is solved without a graph (float64 Newton); one extra Newton
    step taken with autograd then carries the exact implicit derivative dr/ds. Actions beyond
    the domain are clamped (training must not crash on a wild early prediction)."""
    import torch

    # The tiny floor keeps d sqrt/d x finite at an all-zero action (a fresh model predicts exactly that).
    s = torch.sqrt(torch.sum(actions.double() ** 2, dim=(-2, -1), keepdim=True) + 1e-24) / eps
    with torch.no_grad():
        r = torch.from_numpy(solve_norm(s.detach().cpu().numpy(), beta)).to(s.device)
    r_max = 1.0 / math.sqrt(2.0 * beta)
    # One Newton step at the converged root: value unchanged, gradient = 1/g'(r) * ds.
    e = torch.exp(-beta * r * r)
    slope = (e * (1.0 - 2.0 * beta * r * r)).clamp_min(1e-6)
    r = torch.where(r < r_max * (1 - 1e-6), r - (r * e - s) / slope, r)
    factor = (eps * torch.exp(-beta * r * r)).to(actions.dtype)
    return actions / factor


def accumulate_torch(start, actions, template, eps: float, beta: float, leak: float):
    """start (B, V, 3), actions (B, N, V, 3) -> states (B, N, V, 3), differentiable."""
    import torch

    d = unscale_torch(actions, eps, beta)
    x = start
    out = []
    # unbind, not d[:, n]: the backward of each d[:, n] writes a gradient the size of all of d,
    # which makes long horizons quadratic (H = 256: minutes per step instead of seconds).
    for dn in d.unbind(dim=1):
        x = template + (1.0 - leak) * (x - template) + dn
        out.append(x)
    return torch.stack(out, dim=1)
