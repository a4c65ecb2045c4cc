"""Hybrid_SRM_FC (Fig. 2 of Kang et al.) and its two branches as comparison models.

* ``hybrid_srm_fc``: TSRM FC SNN ``L·C -> hidden -> K`` over time (eq. 11) ‖ LSRM FC SNN
  ``T -> hidden -> K`` over the locations of the transposed input (eq. 12), outputs
  concatenated to ``K × (T + L·C)``; scores = spike counts over both, prediction = the class
  with most spikes; loss = λ-weighted spike count (eq. 18); running output = time-weighted
  (eq. 20, ψ).
* ``tactile_snn``: the TSRM branch alone (Tactile-SNN of VT-SNN), spike-count loss.
* ``location_tactile_snn``: the LSRM branch alone (Location Tactile-SNN), eq. 17 loss.

The reference (pkang2017/TactileLocNeurons ``locsnn/models/snn.py``) flattens the tactile
input to ``(taxel, polarity)`` rows (VT-SNN's 156 = 78 taxels × 2 polarities) and the
location SNN visits those rows: here the LSRM "locations" are the ``L·C`` (taxel, polarity)
pairs, taxel-major, visited in a location order over taxels (``graphs.location_order``,
applied per finger) with the polarities of a taxel adjacent — exactly the reference's
``perm`` for its arch / whorl / random variants (one model here, ``location_order`` an
hparam). Each location's input is its T-bin spike train (``X'_in``, the transpose).

Layers are SLAYER ``dense`` layers: no bias, PyTorch's default init scaled by
``weight_scale`` = 10 (slayerPytorch ``spikeLayer.dense``). Linear maps run on all steps
at once; only the spike / refractory recurrence is sequential (:func:`srm.srm_seq`).

Timestep-wise inference (Alg. 1): after ``t`` of ``T`` bins, ``O1(t)`` = TSRM spikes of the
first ``t`` steps (causal, so one full run gives every t by a cumulative sum), ``O2(t)`` =
LSRM on the zero-padded window (all ``T`` windows run as one batch).
"""
from __future__ import annotations

import math
from typing import Any, Callable, ClassVar, Sequence

import torch
from torch import nn, Tensor

from . import graphs, losses, native
from .base import ModelOutput, Streamer, SynLayer, TactileModel
from .registry import register
from .srm import SRMParameters, SRMState, _consts, psp_kernel, srm_seq, srm_step

__all__ = ['SRMFCBase', 'HybridSRMFC', 'TactileSNN', 'LocationTactileSNN', 'SpikingFC',
           'time_weight']

#: VT-SNN / TactileLocNeurons recipe: ``torch.optim.RMSprop(net.parameters(), lr=args.lr,
#: weight_decay=0.5)`` with ``--lr 0.001 --batch_size 8 --epochs 500 --hidden_size 32``
#: (clear-nus/VT_SNN ``vtsnn/train_snn.py``; pkang2017/TactileLocNeurons
#: ``locsnn/train_location_snn.py``); no learning-rate schedule (``lr_step`` 0 = none).
SRM_TRAIN_DEFAULTS: dict[str, Any] = {
    'optimizer': 'rmsprop', 'lr': 1e-3, 'weight_decay': 0.5, 'batch_size': 8,
    'epochs': 500, 'lr_step': 0, 'lr_gamma': 1.0,
}


def time_weight(t: int, n_steps: int, psi: float) -> float:
    """ω of eq. 20: ``1 / (1 + exp(-ψ (t/T - 1)))`` (0.5 at t = T; small early for large ψ).

    ``t`` is the number of bins seen (1..T). The reference (TactileLocNeurons
    ``snn_timestep.py``, ``TIME_CONSTANT`` 10 for containers, 15 for objects, 2 for slip)
    passes the 0-based bin index instead, a shift of one bin.
    """
    return 1.0 / (1.0 + math.exp(-psi * (t / n_steps - 1.0)))


class SpikingFC(nn.Module):
    """Two spiking FC layers ``n_in -> n_hidden -> n_out`` of SRM neurons scanned along
    dim 0 (time for TSRM, locations for LSRM), SLAYER ``dense`` weights (no bias).

    Args:
        n_in, n_hidden, n_out: layer sizes.
        p: :class:`SRMParameters`.
        weight_scale: multiplier of PyTorch's default init (SLAYER default 10).
    """

    def __init__(self, n_in: int, n_hidden: int, n_out: int, p: SRMParameters,
                 weight_scale: float = 10.0):
        super().__init__()
        self.p = p
        self.fc1 = nn.Linear(n_in, n_hidden, bias=False)
        self.fc2 = nn.Linear(n_hidden, n_out, bias=False)
        with torch.no_grad():
            self.fc1.weight.mul_(weight_scale)
            self.fc2.weight.mul_(weight_scale)

    def forward(self, x_seq: Tensor, order: Sequence[int] | Tensor | None = None,
                dropout: float = 0.0) -> tuple[Tensor, Tensor]:
        """Args: ``x_seq (S, N, n_in)`` 0/1 input, S steps (T or locations);
        ``dropout`` p on the hidden spikes entering fc2 (training only, inverted scaling).

        Returns:
            ``(z1, z2)``: hidden spikes ``(S, N, n_hidden)`` and output spikes
            ``(S, N, n_out)``, index order.
        """
        z1, _ = srm_seq(self.fc1(x_seq), self.p, order=order)
        zd = torch.nn.functional.dropout(z1, dropout, training=True) if dropout > 0 else z1
        z2, _ = srm_seq(self.fc2(zd), self.p, order=order)
        return z1, z2

    def from_current(self, i1: Tensor, order: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Same as :meth:`forward` given the first layer's input current ``i1 = fc1(x)``."""
        z1, _ = srm_seq(i1, self.p, order=order)
        z2, _ = srm_seq(self.fc2(z1), self.p, order=order)
        return z1, z2


class SRMFCBase(TactileModel):
    """Shared body of the three SRM FC models (a branch flag pair picks the variant).

    Args:
        n_locations, n_channels, n_steps, n_classes: L, C, T, K (see TactileModel).
        hidden: hidden layer size of each branch (default ``DEFAULT_HIDDEN``: 32 as in
            Fig. 2 and the reference code; 128 for ``hybrid_srm_fc``, chosen on validation).
        lam: λ of eq. 18 (hybrid only).
        target_true, target_false: desired spike counts of the true / other classes
            (``None``: VT-SNN's 150 / 5 scaled to the window the output is counted over,
            :func:`losses.default_count_targets`).
        psi: ψ of eq. 20 (hybrid only; 10 as TactileLocNeurons uses for containers).
        location_order: ``graphs.location_order`` spec (``'loop'``, ``'arch'``,
            ``'whorl'``, ``'random'``, ``'random_paper'`` or a 0-based list).
        order_seed: seed of ``'random'``.
        taxels_per_finger: pad size for the order (default: 39 if L is a multiple).
        theta, tau_sr, tau_ref, scale_ref, tau_rho, scale_rho, ts: :class:`SRMParameters`.
        weight_scale: SLAYER dense init scale.
    """

    USE_TIME: ClassVar[bool] = True
    USE_LOCATION: ClassVar[bool] = True
    #: ``hidden`` when the caller gives none (the reference's ``--hidden_size 32``)
    DEFAULT_HIDDEN: ClassVar[int] = 32
    TRAIN_DEFAULTS: ClassVar[dict[str, Any]] = SRM_TRAIN_DEFAULTS
    #: training-time options set by the recipe (lsn_ros.train.fit: ``dropout``,
    #: ``loss_scale`` 'paper' = eq. 17/18 batch mean | 'slayer' = SLAYER numSpikes)
    hidden_dropout: float = 0.0
    loss_scale: str = 'paper'
    #: ``'window'`` (eq. 17/18 on the whole window) or ``'prefix'`` (eq. 18 after every
    #: labelled prefix, :meth:`loss`; labels ``(N, T)`` from the data)
    step_loss: str = 'window'
    #: the values of the recipe's training options this model takes (recipe.TRAIN_OPTIONS)
    TRAIN_OPTION_VALUES: ClassVar[dict[str, tuple[str, ...]]] = {
        'step_loss': ('window',)}

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 hidden: int | None = None, lam: float = 1.0,
                 target_true: float | None = None,
                 target_false: float | None = None, psi: float = 10.0,
                 location_order: str | list[int] | None = 'loop', order_seed: int = 0,
                 taxels_per_finger: int | None = None, theta: float = 10.0,
                 tau_sr: float = 10.0, tau_ref: float = 1.0, scale_ref: float = 2.0,
                 tau_rho: float = 1.0, scale_rho: float = 1.0, ts: float = 1.0,
                 weight_scale: float = 10.0):
        if isinstance(location_order, tuple):
            location_order = list(location_order)
        hidden = self.DEFAULT_HIDDEN if hidden is None else hidden
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, hidden=hidden, lam=lam,
                         target_true=target_true, target_false=target_false, psi=psi,
                         location_order=location_order, order_seed=order_seed,
                         taxels_per_finger=taxels_per_finger, theta=theta, tau_sr=tau_sr,
                         tau_ref=tau_ref, scale_ref=scale_ref, tau_rho=tau_rho,
                         scale_rho=scale_rho, ts=ts, weight_scale=weight_scale)
        for name, v in (('n_locations', n_locations), ('n_channels', n_channels),
                        ('n_steps', n_steps), ('n_classes', n_classes), ('hidden', hidden)):
            if int(v) < 1:
                raise ValueError(f'{self.name}: {name} must be >= 1, got {v}')
        self.p = SRMParameters(theta, tau_sr, tau_ref, scale_ref, tau_rho, scale_rho,
                               ts).check()
        self.n_sites = n_locations * n_channels  # LSRM "locations": (taxel, polarity) pairs
        # desired counts scaled from VT-SNN's 150 / 5 over the window each output counts:
        # T bins of 325, L·C locations of 156, T + L·C of 481 (TactileLocNeurons configs)
        window, ref = {(True, False): (n_steps, 325), (False, True): (self.n_sites, 156),
                       (True, True): (n_steps + self.n_sites, 481)}[
                           (self.USE_TIME, self.USE_LOCATION)]
        dt, df = losses.default_count_targets(window, ref)
        self.target_true = float(dt if target_true is None else target_true)
        self.target_false = float(df if target_false is None else target_false)
        self.lam, self.psi = float(lam), float(psi)
        if self.USE_TIME:
            self.tsrm = SpikingFC(self.n_sites, hidden, n_classes, self.p, weight_scale)
        if self.USE_LOCATION:
            self.lsrm = SpikingFC(n_steps, hidden, n_classes, self.p, weight_scale)
            taxels = graphs.location_order(location_order, n_locations, taxels_per_finger,
                                           seed=order_seed)
            sites = [t * n_channels + c for t in taxels for c in range(n_channels)]
            self.register_buffer('site_order', torch.tensor(sites, dtype=torch.long),
                                 persistent=False)

    # ------------------------------------------------------------------ branches
    def _time_in(self, x: Tensor) -> Tensor:
        """``(N, L, C, T) -> (T, N, L·C)``: one input vector per time step."""
        return x.reshape(x.shape[0], self.n_sites, x.shape[-1]).permute(2, 0, 1)

    def _location_in(self, x: Tensor) -> Tensor:
        """``(N, L, C, T) -> (L·C, N, T)``: the transposed input ``X'``, one T-vector per
        (taxel, polarity) location."""
        return x.reshape(x.shape[0], self.n_sites, x.shape[-1]).permute(1, 0, 2)

    def forward(self, x: Tensor) -> ModelOutput:
        """Args: ``x (N, L, C, T)`` 0/1 spikes.

        Returns:
            ModelOutput with ``scores (N, K)`` spike counts (TSRM over T + LSRM over L·C),
            ``branches`` ``{'tsrm', 'lsrm'}`` counts (hybrid), ``spikes`` per layer
            (``'input'``, ``'tsrm.fc1'`` ``(T, N, H)``, ``'tsrm.fc2'`` ``(T, N, K)``,
            ``'lsrm.fc1'`` ``(L·C, N, H)``, ``'lsrm.fc2'`` ``(L·C, N, K)``) and ``extra``
            ``{'o1': (T, N, K), 'o2': (L·C, N, K)}`` output spike trains.
        """
        self.check_input(x)
        spikes: dict[str, Tensor] = {'input': x}
        extra: dict[str, Tensor] = {}
        counts: dict[str, Tensor] = {}
        if self.USE_TIME:
            z1, o1 = self.tsrm(self._time_in(x), dropout=self._p_drop())
            spikes['tsrm.fc1'], spikes['tsrm.fc2'] = z1, o1
            extra['o1'] = o1
            counts['tsrm'] = o1.sum(0)
        if self.USE_LOCATION:
            z1, o2 = self.lsrm(self._location_in(x), self.site_order,
                               dropout=self._p_drop())
            spikes['lsrm.fc1'], spikes['lsrm.fc2'] = z1, o2
            extra['o2'] = o2
            counts['lsrm'] = o2.sum(0)
        scores = sum(counts.values())
        branches = counts if len(counts) > 1 else {}
        return ModelOutput(scores=scores, branches=branches, spikes=spikes, extra=extra)

    # ------------------------------------------------------------------ decisions
    def _decision(self, c1: Tensor | None, c2: Tensor | None, t: int) -> ModelOutput:
        """Decision after ``t`` bins from the branch counts (eq. 20 for the hybrid)."""
        if c1 is not None and c2 is not None:
            w = time_weight(t, self.n_steps, self.psi)
            return ModelOutput(scores=(1.0 - w) * c1 + w * c2,
                               branches={'tsrm': c1, 'lsrm': c2, 'hybrid': c1 + c2})
        return ModelOutput(scores=c1 if c1 is not None else c2)

    def running_output(self, out: ModelOutput, t: int) -> ModelOutput:
        """Decision after ``t`` of T bins given the output on the zero-padded window:
        TSRM spikes of the first ``t`` steps (Alg. 1), LSRM spikes of the padded window,
        time-weighted for the hybrid (eq. 20)."""
        c1 = out.extra['o1'][:t].sum(0) if self.USE_TIME else None
        c2 = out.extra['o2'].sum(0) if self.USE_LOCATION else None
        return self._decision(c1, c2, t)

    @torch.no_grad()
    def _lsrm_prefix_counts(self, x: Tensor, chunk: int = 8) -> Tensor:
        """``(T, N, K)`` LSRM output counts on every zero-padded window ``x[..., :t]``.

        The first layer's input for window t is ``sum_{s<t} W1[:, s] x[:, s]``: a cumulative
        sum over bins gives all T windows, and the location scan runs them as one batch
        (``chunk`` samples at a time).
        """
        T = self.n_steps
        xl = self._location_in(x)                                     # (S, N, T)
        w1t = self.lsrm.fc1.weight.t()                                # (T, H)
        cols = []
        for n0 in range(0, x.shape[0], chunk):
            xc = xl[:, n0:n0 + chunk]
            n = xc.shape[1]
            i1 = (xc.unsqueeze(-1) * w1t).cumsum(2)                   # (S, n, T, H)
            i1 = i1.permute(0, 2, 1, 3).reshape(self.n_sites, T * n, -1)
            _, o2 = self.lsrm.from_current(i1, self.site_order)
            cols.append(o2.sum(0).reshape(T, n, -1))
        return torch.cat(cols, 1)

    @torch.no_grad()
    def timestep_scores(self, x: Tensor) -> dict[str, Tensor]:
        """Timestep-wise inference (Alg. 1) for t = 1..T in one pass.

        Returns:
            ``{'tsrm', 'lsrm', 'hybrid', 'time_weighted'}`` (hybrid) or ``{'hybrid'}``
            (one branch), each ``(T, N, K)``.
        """
        self.check_input(x)
        c1 = self.tsrm(self._time_in(x))[1].cumsum(0) if self.USE_TIME else None
        c2 = self._lsrm_prefix_counts(x) if self.USE_LOCATION else None
        if c1 is not None and c2 is not None:
            w = torch.tensor([time_weight(t, self.n_steps, self.psi)
                              for t in range(1, self.n_steps + 1)], dtype=c1.dtype)
            w = w.reshape(-1, 1, 1)
            return {'tsrm': c1, 'lsrm': c2, 'hybrid': c1 + c2,
                    'time_weighted': (1 - w) * c1 + w * c2}
        return {'hybrid': c1 if c1 is not None else c2}

    def window_scorer(self) -> Callable[[Tensor], Tensor]:
        """``score(x (N, L, C, T)) -> (N, K)``: the decision after a whole window (eq. 20
        at t = T) from the model's current weights, without autograd.

        With both branches, finite float32/64 CPU weights and the native kernels, one C
        call per batch (``native.srm_fc_window``) runs every neuron as the recurrent
        :func:`srm.srm_step` (the form the streamer runs) and each linear map over its
        nonzero inputs in ascending order, a sample at a time: a sample's scores do not
        depend on its batch. :meth:`forward` computes the PSP as a Toeplitz matmul
        instead, so float rounding may differ at a threshold: a potential within
        rounding of it can fire in one and not the other.
        Otherwise: the base class's ``running_output(self(x), T)``.
        """
        torch_score = super().window_scorer()
        w = [self.tsrm.fc1.weight, self.tsrm.fc2.weight, self.lsrm.fc1.weight,
             self.lsrm.fc2.weight] if self.USE_TIME and self.USE_LOCATION else []
        if not w or not native.usable(*w) or \
                not all(bool(torch.isfinite(t).all()) for t in w):
            return torch_score
        tw1, tw2, lw1, lw2 = (t.detach().contiguous() for t in
                              (w[0].t(), w[1], w[2].t(), w[3]))
        order = self.site_order.contiguous()
        k = (*_consts(self.p), float(self.p.theta))
        h, dtype = tw1.shape[1], tw1.dtype
        n_scratch = h * (self.n_sites + self.n_steps + 5) + 6 * self.n_classes

        def score(x: Tensor) -> Tensor:
            self.check_input(x)
            scratch = torch.empty(n_scratch, dtype=dtype)   # per call: thread-safe
            xs = x.detach().reshape(x.shape[0], self.n_sites, self.n_steps).to(dtype)
            c1, c2 = (torch.empty(x.shape[0], self.n_classes, dtype=dtype) for _ in '12')
            native.srm_fc_window(xs.contiguous(), tw1, tw2, lw1, lw2, order, scratch, c1, c2,
                                 *k)
            return self._decision(c1, c2, self.n_steps).scores
        return score

    def streamer(self, batch_size: int = 1) -> 'SRMFCStreamer':
        """Incremental, lazy streamer: TSRM O(1) per bin, LSRM first-layer current updated
        per bin and scanned only when an output is asked for (cost independent of T)."""
        return SRMFCStreamer(self, batch_size)

    # ------------------------------------------------------------------ training
    def _p_drop(self) -> float:
        return float(self.hidden_dropout) if self.training else 0.0

    @property
    def loss_reduction(self) -> str:
        """``'sum'`` over the batch for SLAYER's loss, else ``'mean'`` (train.fit)."""
        return 'sum' if self.loss_scale == 'slayer' else 'mean'

    def loss(self, out: ModelOutput, y: Tensor) -> Tensor:
        """Eq. 18 (hybrid: TSRM count + λ·LSRM count) or eq. 17 (one branch); with
        ``loss_scale='slayer'`` the same error as SLAYER's numSpikes over the
        concatenated window (:func:`losses.slayer_spike_count_loss`, batch sum); with
        ``step_loss='prefix'`` (or labels ``y (N, T)``) eq. 18 after every labelled
        prefix (:meth:`prefix_loss`).

        Raises:
            ValueError: an unknown ``loss_scale`` / ``step_loss``, or the prefix loss with
                SLAYER's scale.
        """
        if self.step_loss not in ('window', 'prefix'):
            raise ValueError(f"{self.name}: step_loss must be 'window' or 'prefix', got "
                             f'{self.step_loss!r}')
        if self.loss_scale not in ('paper', 'slayer'):
            raise ValueError(f"loss_scale must be 'paper' or 'slayer', got "
                             f'{self.loss_scale!r}')
        if self.step_loss == 'prefix' or y.dim() == 2:
            if self.loss_scale != 'paper':
                raise ValueError(f"{self.name}: the prefix loss is eq. 18; use "
                                 f"loss_scale 'paper', not {self.loss_scale!r}")
            return self.prefix_loss(out, y)
        if self.loss_scale == 'slayer':
            seq = [out.extra[k] * (self.lam if k == 'o2' and self.USE_TIME else 1.0)
                   for k in ('o1', 'o2') if k in out.extra]
            o_seq = torch.cat(seq, 0)
            return losses.slayer_spike_count_loss(o_seq, y, self.target_true,
                                                  self.target_false,
                                                  psp_kernel(o_seq.shape[0], self.p))
        if self.USE_TIME and self.USE_LOCATION:
            return losses.weighted_spike_count_loss(
                out.extra['o1'].sum(0), out.extra['o2'].sum(0), y, self.target_true,
                self.target_false, self.lam)
        return losses.spike_count_loss(out.scores, y, self.target_true, self.target_false)

    def prefix_counts(self, out: ModelOutput, ts: Tensor) -> tuple[Tensor, Tensor]:
        """Branch counts after each prefix of ``ts``, with autograd: what the streamer's
        running output (Alg. 1) counts after ``t`` bins.

        TSRM is causal: its count after ``t`` bins is ``o1[:t].sum(0)`` of the whole-window
        pass. LSRM runs once more per prefix on the zero-padded window ``x[..., :t]``
        (its first layer's input is masked), one batch for all prefixes.

        Args:
            out: :meth:`forward`'s output (its ``spikes['input']`` and ``extra['o1']``).
            ts: ``(P,)`` prefix lengths in ``1..T``.

        Returns:
            ``(c1, c2)``, each ``(P, N, K)``.
        """
        if not (self.USE_TIME and self.USE_LOCATION):
            raise ValueError(f'{self.name}: prefix counts need both branches')
        ts = ts.to(torch.long)
        c1 = out.extra['o1'].cumsum(0)[ts - 1]                             # (P, N, K)
        x = out.spikes['input']
        xl = self._location_in(x)                                           # (S, N, T)
        keep = (torch.arange(self.n_steps, device=xl.device) < ts[:, None]).to(xl.dtype)
        xp = (xl.unsqueeze(1) * keep[None, :, None, :]).flatten(1, 2)       # (S, P·N, T)
        _, o2 = self.lsrm(xp, self.site_order, dropout=self._p_drop())
        c2 = o2.sum(0).reshape(len(ts), x.shape[0], -1)
        return c1, c2

    def prefix_loss(self, out: ModelOutput, y_steps: Tensor) -> Tensor:
        r"""Eq. 18 after every labelled prefix of the window (the timestep-wise inference
        of Alg. 1 trained, not only evaluated), the mean over labelled (sample, prefix)
        pairs.

        .. math::
            \mathcal{L} = \operatorname{mean}_{(n, t):\, y_{n,t} \ge 0}\;
                \tfrac{1}{2} \sum_k \Big(\sum_{\nu \le t} o_{1,k}(\nu)
                + \lambda \sum_l o^{(t)}_{2,k}(l) - \tfrac{t + LC}{T + LC}\,
                \hat{c}_{k}(y_{n,t})\Big)^2

        where :math:`o^{(t)}_2` is LSRM's output on the window zero-padded after ``t``
        bins (:meth:`prefix_counts`) and the desired counts shrink with the outputs a
        prefix has (``t`` TSRM steps and the ``L·C`` LSRM locations of ``T + L·C``).

        Args:
            out: :meth:`forward`'s output.
            y_steps: ``(N, T)`` class index after each prefix ``t = 1..T`` (column
                ``t - 1``), ``-1`` where that prefix takes no loss.

        Raises:
            ValueError: ``y_steps`` not ``(N, T)``, or no prefix labelled.
        """
        n = out.extra['o1'].shape[1]
        if y_steps.dim() != 2 or tuple(y_steps.shape) != (n, self.n_steps):
            raise ValueError(f'{self.name}: the prefix loss needs labels (N, T) = '
                             f'({n}, {self.n_steps}) per prefix, got {tuple(y_steps.shape)}')
        cols = (y_steps >= 0).any(0).nonzero().flatten()
        if not len(cols):
            raise ValueError(f'{self.name}: no prefix of the batch is labelled')
        ts = cols + 1
        c1, c2 = self.prefix_counts(out, ts)
        yy = y_steps[:, cols].t()                                           # (P, N)
        mask = yy >= 0
        scale = ((ts + self.n_sites).to(c1.dtype) / (self.n_steps + self.n_sites))[:, None]
        d = losses.desired_counts(yy.clamp(min=0).flatten(), self.n_classes,
                                  self.target_true, self.target_false, dtype=c1.dtype)
        d = d.reshape(*yy.shape, -1) * scale[..., None]
        err = 0.5 * (((c1 + self.lam * c2) - d) ** 2).sum(-1)              # (P, N)
        return (err * mask).sum() / mask.sum()

    def synops_layers(self) -> list[SynLayer]:
        """FC layers: TSRM ones run T steps (rate F1), LSRM ones L·C locations (F2)."""
        h, k, T, s = self.config['kwargs']['hidden'], self.n_classes, self.n_steps, \
            self.n_sites
        layers = []
        if self.USE_TIME:
            layers += [SynLayer('tsrm.fc1', h, s, 'input', 'time', T),
                       SynLayer('tsrm.fc2', k, h, 'tsrm.fc1', 'time', T)]
        if self.USE_LOCATION:
            layers += [SynLayer('lsrm.fc1', h, T, 'input', 'location', s),
                       SynLayer('lsrm.fc2', k, h, 'lsrm.fc1', 'location', s)]
        return layers


class SRMFCStreamer(Streamer):
    """Bin-by-bin inference with explicit state, equal to :meth:`timestep_scores`.

    Lazy: :meth:`update` feeds a bin and only updates state, :meth:`output` computes the
    running decision when it is asked for (:meth:`step` = both), so a caller that decides
    every ``stride`` bins pays the location scan once per decision, not once per bin.

    * TSRM: one SRM step per layer per bin (O(1); one native C call per layer when the
      kernels are there, bitwise equal to :func:`srm_step`).
    * LSRM: bin ``t`` is input feature ``t`` of every location, so :meth:`update` adds one
      column of ``W1`` to the first layer's input current (``O(L·C·H)``); :meth:`output`
      runs the two location scans on it (``O(L·C)`` steps, cost independent of T), the
      same :meth:`SpikingFC.from_current` the non-lazy path ran at every bin, so outputs
      are those of that path exactly.
    """

    model: SRMFCBase
    #: use the native per-bin kernels when they are built (False: the torch ops)
    use_native: bool = True

    def reset(self) -> None:
        """Start a new window (no bins seen). Takes the model's current weights (detached
        views: no autograd graph, no ``no_grad`` needed per bin) and dtype."""
        m = self.model
        n = self.batch_size
        w = next(m.parameters())
        self.t = 0
        self._dtype, self._device = w.dtype, w.device
        self._native = self.use_native and native.usable(w)
        a, c, ar, cr = _consts(m.p)
        self._k = (a, c, ar, cr, float(m.p.theta))
        self._out: ModelOutput | None = None
        z = lambda *shape: torch.zeros(shape, dtype=w.dtype, device=w.device)  # noqa: E731
        if m.USE_TIME:
            self._tw = (m.tsrm.fc1.weight.detach(), m.tsrm.fc2.weight.detach())
            hk = (m.tsrm.fc1.out_features, m.n_classes)
            self._s: list[SRMState | None] = [None, None]
            if self._native:  # state updated in place by the kernel
                self._s = [SRMState(*(z(n, f) for _ in range(4))) for f in hk]
                self._z = [z(n, f) for f in hk]
                self._steppers = [native.srm_stepper(*st, o, *self._k)
                                  for st, o in zip(self._s, self._z)]
            self._c1 = z(n, m.n_classes)
        if m.USE_LOCATION:
            self._lw1 = m.lsrm.fc1.weight.detach()                      # (H, T)
            self._lw1t = self._lw1.t().contiguous()                      # (T, H)
            self._lw1_finite = bool(torch.isfinite(self._lw1).all())
            self._lw2 = m.lsrm.fc2.weight.detach().contiguous()         # (K, H)
            h = self._lw1.shape[0]
            self._i1 = z(m.n_sites, n, h)
            if self._native:
                self._scratch = z(5 * n * h + 4 * n * m.n_classes)

    def _tsrm_step(self, k: int, i: Tensor) -> Tensor:
        """Layer ``k`` (0, 1) of the TSRM branch: one SRM step on ``i (N, F)``."""
        if self._native:
            st, o = self._s[k], self._z[k]
            native.srm_step(i.contiguous(), st.h, st.g, st.hr, st.gr, o, *self._k)
            return o
        o, self._s[k] = srm_step(i, self._s[k], self.model.p)
        return o

    def update(self, frame: Tensor) -> None:
        """Feed one bin ``frame: (N, L, C)``; update the state only (no decision).

        Raises:
            ValueError: on a wrong frame shape, or past T bins without :meth:`reset`.
        """
        m = self.model
        if tuple(frame.shape) != (self.batch_size, m.n_locations, m.n_channels):
            raise ValueError(f'{m.name} streamer: expected frame (N={self.batch_size}, '
                             f'L={m.n_locations}, C={m.n_channels}), got '
                             f'{tuple(frame.shape)}')
        if self.t >= m.n_steps:
            raise ValueError(f'window full ({self.t} bins): call reset() for a new window')
        xt = frame.reshape(self.batch_size, m.n_sites).to(device=self._device,
                                                          dtype=self._dtype)
        if m.USE_TIME:
            w1, w2 = self._tw
            z1 = self._tsrm_step(0, torch.nn.functional.linear(xt, w1))
            self._c1 += self._tsrm_step(1, torch.nn.functional.linear(z1, w2))
        if m.USE_LOCATION:
            # (S, N, 1) * (H,): column t of W1 added where location s fired in bin t
            self._i1 += xt.t().unsqueeze(-1) * self._lw1[:, self.t]
        self.t += 1
        self._out = None

    def update_seq(self, x_seq: Tensor) -> None:
        """Feed ``k`` bins ``x_seq: (k, N, L, C)`` in order; the state afterwards is
        bitwise that of ``k`` :meth:`update` calls (the same ops per bin, in the same
        order, without the per-call checks and lookups).

        Raises:
            ValueError: on a wrong shape, or more bins than the window has left.
        """
        m = self.model
        k = int(x_seq.shape[0]) if x_seq.dim() == 4 else -1
        if tuple(x_seq.shape[1:]) != (self.batch_size, m.n_locations, m.n_channels):
            raise ValueError(f'{m.name} streamer: expected bins (k, N={self.batch_size}, '
                             f'L={m.n_locations}, C={m.n_channels}), got '
                             f'{tuple(x_seq.shape)}')
        if self.t + k > m.n_steps:
            raise ValueError(f'window full ({self.t} + {k} bins > {m.n_steps}): call '
                             'reset() for a new window')
        xs = x_seq.reshape(k, self.batch_size, m.n_sites).to(device=self._device,
                                                             dtype=self._dtype)
        linear = torch.nn.functional.linear
        if m.USE_TIME:
            w1, w2 = self._tw
            c1 = self._c1
            if self._native:
                s0, s1 = self._steppers
                for xt in xs:
                    c1 += s1(linear(s0(linear(xt, w1)), w2))
            else:
                for xt in xs:
                    c1 += self._tsrm_step(1, linear(self._tsrm_step(0, linear(xt, w1)), w2))
        if m.USE_LOCATION:
            self._add_columns(xs)
        self.t += k
        self._out = None

    def _add_columns(self, xs: Tensor) -> None:
        """LSRM input current of bins ``xs: (k, N, S)``: ``i1[s, n] += xs[t, n, s] *
        W1[:, self.t + t]`` bin after bin, the additions :meth:`update` makes. With
        finite weights a bin without spikes adds ``0 * w = ±0`` (no change) and is
        skipped."""
        lw1t, i1 = self._lw1t, self._i1
        fired = xs.flatten(1).any(1).tolist() if self._lw1_finite else [True] * len(xs)
        for j, (xt, f) in enumerate(zip(xs, fired), start=self.t):
            if f:
                i1 += xt.t().unsqueeze(-1) * lw1t[j]

    def _compute_output(self) -> ModelOutput:
        """The running decision (eq. 20) after the bins fed so far;
        :meth:`Streamer.output` calls it once per bin."""
        m = self.model
        c1 = self._c1.clone() if m.USE_TIME else None
        c2 = None
        if m.USE_LOCATION:
            if self._native:
                c2 = torch.empty(self.batch_size, m.n_classes, dtype=self._dtype,
                                 device=self._device)
                native.srm_fc_scan(self._i1, m.site_order, self._lw2, self._scratch, c2,
                                   *self._k)
            else:
                _, o2 = m.lsrm.from_current(self._i1, m.site_order)
                c2 = o2.sum(0)
        return m._decision(c1, c2, self.t)


@register('hybrid_srm_fc')
class HybridSRMFC(SRMFCBase):
    """Hybrid_SRM_FC (Fig. 2): TSRM FC SNN over time ‖ LSRM FC SNN over locations.

    Defaults chosen on validation splits of two datasets (docs/results.md
    "Validation evidence"): the reference's recipe (``SRM_TRAIN_DEFAULTS``) plus input
    augmentation, spike drop 0.1 and a time shift of up to ±5 bins; hidden layers of 128
    instead of the reference's 32 (with the augmentation on, higher final and last-5-epoch
    validation accuracy on both datasets). The reference's model and recipe:
    ``--model-arg hidden=32 --spike-drop 0 --time-shift 0``.
    """

    TRAIN_DEFAULTS: ClassVar[dict[str, Any]] = {**SRM_TRAIN_DEFAULTS, 'spike_drop': 0.1,
                                                'time_shift': 5}
    DEFAULT_HIDDEN: ClassVar[int] = 128
    TRAIN_OPTION_VALUES: ClassVar[dict[str, tuple[str, ...]]] = {
        'step_loss': ('window', 'prefix')}

    USE_TIME = True
    USE_LOCATION = True


@register('tactile_snn')
class TactileSNN(SRMFCBase):
    """Tactile-SNN (VT-SNN): the TSRM branch alone, spike-count loss."""

    USE_TIME = True
    USE_LOCATION = False


@register('location_tactile_snn')
class LocationTactileSNN(SRMFCBase):
    """Location Tactile-SNN: the LSRM branch alone, location spike-count loss (eq. 17)."""

    USE_TIME = False
    USE_LOCATION = True
