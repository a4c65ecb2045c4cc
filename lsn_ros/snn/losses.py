"""Training losses of the paper as pure functions (the models' ``loss`` methods call them).

* :func:`spike_count_loss` — spike-count loss (eq. 17; also Tactile-SNN's NumSpikes loss),
* :func:`weighted_spike_count_loss` — λ-weighted spike-count loss of Hybrid_SRM_FC (eq. 18),
* :func:`mse_one_hot_loss` — MSE to the one-hot label of Hybrid_LIF_GNN (eq. 19).

Desired counts for the true / false class are task hyper-parameters "set as in VT-SNN":
150 / 5 for T = 325 (Objects-v1, Containers-v1), 80 / 5 for T = 150 (slip), the same counts
for the time, the location and the hybrid outputs (pkang2017/TactileLocNeurons
``network_config/*.yml`` ``tgtSpikeCount``), counted over windows of 325 bins, 156
locations and 481 = 325 + 156 steps. :func:`default_count_targets` scales them with the
window.

Note on form: these are the paper's equations, ``1/2 sum_k (count_k - desired_k)^2`` per
sample, averaged over the batch. SLAYER's ``numSpikes`` (what the reference code trains
with) spreads the count error over the target window of S steps, passes it back through
the PSP kernel and **sums** over the batch: :func:`slayer_spike_count_loss`. Its gradient
w.r.t. an output spike at step τ is ``(count - desired) / S · Σ_{u ≤ S-1-τ} ε(u)`` per
sample, i.e. ``N · K_ε / S`` times the eq.-17 gradient (0.45× for the hybrid's S = 481,
batch 8, ε with τ_sr = 10), fading to 0 at the end of the window. RMSProp normalises the
gradient scale away, but not its ratio to the weight decay (0.5): the reference therefore
regularises about 2.2× harder than eq. 17 with the same recipe. ``loss_scale='slayer'`` on
the SRM models selects it.

* :func:`mse_one_hot_loss` takes ``smoothing`` ε: targets ``(1 - ε)·one_hot + ε/K``.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ['default_count_targets', 'desired_counts', 'spike_count_loss',
           'weighted_spike_count_loss', 'slayer_spike_count_loss', 'mse_one_hot_loss',
           'smoothed_one_hot']


def default_count_targets(window: int, reference: int = 325) -> tuple[int, int]:
    """Desired spike counts ``(true, false)`` for an output counted over ``window`` steps.

    VT-SNN's 150 / 5 belong to a window of ``reference`` steps: 325 time bins (Tactile-SNN),
    156 locations (the location SNN of TactileLocNeurons, ``tgtSpikeRegion`` stop 156) or
    325 + 156 = 481 (the hybrid, stop 481). ``true = round(150 * window / reference)``
    (e.g. 115 for T = 250 bins; VT-SNN used 80 at T = 150 where this gives 69) and
    ``false = min(5, max(1, true // 10))``. Pass explicit targets to a model for others.
    """
    if window < 1 or reference < 1:
        raise ValueError(f'window and reference must be >= 1, got {window}, {reference}')
    true = max(2, round(150 * window / reference))
    return true, min(5, max(1, true // 10))


def _check(counts: Tensor, y: Tensor) -> None:
    if counts.dim() != 2:
        raise ValueError(f'counts must be (N, K), got {tuple(counts.shape)}')
    if y.dim() != 1 or y.shape[0] != counts.shape[0]:
        raise ValueError(f'y must be (N,) class indices for counts {tuple(counts.shape)}, '
                         f'got {tuple(y.shape)}')
    if y.numel() and (int(y.min()) < 0 or int(y.max()) >= counts.shape[1]):
        raise ValueError(f'y has class indices outside 0..{counts.shape[1] - 1}')


def desired_counts(y: Tensor, n_classes: int, target_true: float, target_false: float,
                   *, dtype: torch.dtype = torch.float32) -> Tensor:
    """``(N, K)`` desired spike counts: ``target_true`` at the label, ``target_false``
    elsewhere."""
    out = torch.full((y.shape[0], n_classes), float(target_false), dtype=dtype,
                     device=y.device)
    out[torch.arange(y.shape[0], device=y.device), y.long()] = float(target_true)
    return out


def spike_count_loss(counts: Tensor, y: Tensor, target_true: float, target_false: float
                     ) -> Tensor:
    r"""Spike-count loss (eq. 17), batch mean.

    .. math::
        \mathcal{L} = \frac{1}{2} \sum_k \Big(\sum_\nu o_k(\nu) - \hat{c}_k\Big)^2

    Args:
        counts: ``(N, K)`` output spike counts (summed over time T for Tactile-SNN, over the
            locations for the location SNN).
        y: ``(N,)`` class indices.
        target_true: desired count of the true class.
        target_false: desired count of every other class.

    Returns:
        scalar loss.
    """
    _check(counts, y)
    d = desired_counts(y, counts.shape[1], target_true, target_false, dtype=counts.dtype)
    return 0.5 * ((counts - d) ** 2).sum(1).mean()


def weighted_spike_count_loss(counts_time: Tensor, counts_location: Tensor, y: Tensor,
                              target_true: float, target_false: float, lam: float = 1.0
                              ) -> Tensor:
    r"""λ-weighted spike-count loss of Hybrid_SRM_FC (eq. 18), batch mean.

    .. math::
        \mathcal{L}_1 = \frac{1}{2} \sum_k \Big(\big(\sum_t o_k(t)
            + \lambda \sum_l o_k(l)\big) - \hat{c}_k\Big)^2

    Args:
        counts_time: ``(N, K)`` TSRM output counts over T.
        counts_location: ``(N, K)`` LSRM output counts over the locations.
        y: ``(N,)`` class indices.
        target_true, target_false: desired counts over the T + N concatenated outputs.
        lam: λ, the weight of the location branch (1 in the paper; 0.5 also reported).
    """
    if counts_time.shape != counts_location.shape:
        raise ValueError(f'branch counts differ in shape: {tuple(counts_time.shape)} vs '
                         f'{tuple(counts_location.shape)}')
    return spike_count_loss(counts_time + lam * counts_location, y, target_true,
                            target_false)


def slayer_spike_count_loss(o_seq: Tensor, y: Tensor, target_true: float,
                            target_false: float, psp: Tensor) -> Tensor:
    r"""SLAYER's ``numSpikes`` loss (slayerPytorch ``spikeLoss.numSpikes``, Ts = 1, the
    whole window as target region), **summed** over the batch as SLAYER does.

    .. math::
        e_k[t] = \big(\varepsilon * (o_k - \mathrm{sg}(o_k))\big)[t]
                 + \frac{\mathrm{sg}(c_k) - \hat{c}_k}{S}, \qquad
        \mathcal{L} = \frac{1}{2} \sum_{n, k, t} e_k[t]^2

    (``sg`` = no gradient: SLAYER computes the count error in numpy). The value is
    ``Σ (c - ĉ)² / (2 S)``; the gradient w.r.t. ``o_k[τ]`` is
    ``(c_k - ĉ_k) / S · Σ_{u=0}^{S-1-τ} ε(u)`` (the end-of-window fade). Computed in that
    closed form (no convolution).

    Args:
        o_seq: ``(S, N, K)`` output spike trains over the target window (for the hybrid,
            TSRM's T steps then λ · LSRM's L·C locations, as the reference concatenates).
        y: ``(N,)`` class indices.
        target_true, target_false: desired counts over the window.
        psp: ``(≥ S,)`` the PSP kernel ε(0), ε(1), ... (:func:`lsn_ros.snn.srm.psp_kernel`).

    Returns:
        scalar loss (batch sum).
    """
    if o_seq.dim() != 3:
        raise ValueError(f'o_seq must be (S, N, K), got {tuple(o_seq.shape)}')
    S = o_seq.shape[0]
    if psp.dim() != 1 or psp.shape[0] < S:
        raise ValueError(f'psp must be a (>= {S},) kernel, got {tuple(psp.shape)}')
    counts = o_seq.sum(0)
    _check(counts, y)
    d = desired_counts(y, counts.shape[1], target_true, target_false, dtype=counts.dtype)
    err = ((counts - d) / S).detach()                                   # (N, K)
    mass = torch.cumsum(psp[:S].to(o_seq.dtype), 0).flip(0)             # (S,): K(S-1-τ)
    grad_path = (mass[:, None, None] * (o_seq - o_seq.detach())).sum(0)  # value 0
    return 0.5 * S * (err ** 2).sum() + (err * grad_path).sum()


def smoothed_one_hot(y: Tensor, n_classes: int, smoothing: float = 0.0,
                     dtype: torch.dtype = torch.float32) -> Tensor:
    """``(N, K)`` targets ``(1 - ε)·one_hot(y) + ε/K`` (label smoothing, ε in [0, 1))."""
    if not 0.0 <= float(smoothing) < 1.0:
        raise ValueError(f'label smoothing must be in [0, 1), got {smoothing}')
    one_hot = torch.nn.functional.one_hot(y.long(), n_classes).to(dtype)
    if smoothing:
        one_hot = one_hot * (1.0 - float(smoothing)) + float(smoothing) / n_classes
    return one_hot


def mse_one_hot_loss(out: Tensor, y: Tensor, *, reduction: str = 'mean',
                     smoothing: float = 0.0) -> Tensor:
    r"""MSE between the decision vector and the one-hot label (eq. 19).

    .. math::
        \mathcal{L}_2 = \lVert y - O' \rVert^2

    Args:
        out: ``(N, K)`` decision vector ``O'`` (firing rates).
        y: ``(N,)`` class indices.
        reduction: ``'mean'`` = mean over N and K, as ``torch.nn.MSELoss()`` in the
            TactileSGNet / Hybrid_LIF_GNN reference code; ``'batchmean'`` = the squared norm
            of eq. 19 per sample (sum over K), mean over N.
        smoothing: label smoothing ε (:func:`smoothed_one_hot`; 0 = the paper's one-hot).
    """
    _check(out, y)
    one_hot = smoothed_one_hot(y, out.shape[1], smoothing, out.dtype)
    sq = (out - one_hot) ** 2
    if reduction == 'mean':
        return sq.mean()
    if reduction == 'batchmean':
        return sq.sum(1).mean()
    raise ValueError(f"reduction must be 'mean' or 'batchmean', got {reduction!r}")
