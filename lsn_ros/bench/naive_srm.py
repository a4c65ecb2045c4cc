"""A naive per-step reference of the SRM FC models (hybrid_srm_fc, tactile_snn,
location_tactile_snn) for ``lsn-ros bench models``.

It uses the model's own weights and does what a literal reading of eqs. 11 / 12 does: a
Python loop over every time step (TSRM) and every location in the location order (LSRM);
at each step it calls the FC layer on that step's input and evaluates the membrane
potential as explicit kernel sums over the whole history,

    u[k] = sum_{j <= k} eps(k - j) * i[j] + sum_{j < k} eta(k - j) * z[j],

with the same untruncated SRM-alpha kernels, SLAYER surrogate and non-differentiated
refractory path as :mod:`lsn_ros.snn.srm`. Autograd works through it, so the benchmark
can time training steps too. Outputs equal the model's forward (compare in float64:
in float32 the two summation orders can flip a spike whose potential is within ~1e-5 of
the threshold).
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn

from lsn_ros.snn.base import ModelOutput
from lsn_ros.snn.srm import SlayerSpike, SRMParameters, psp_kernel, refractory_kernel
from lsn_ros.snn.srm_fc import SRMFCBase

__all__ = ['NOTE', 'naive_for', 'naive_forward']

#: what ``lsn-ros bench models`` prints about this reference
NOTE = 'naive_srm: per-step FC + explicit SRM kernel sums'


def _naive_two_layers(inputs: list[Tensor], fc1: nn.Linear, fc2: nn.Linear,
                      p: SRMParameters) -> tuple[list[Tensor], list[Tensor]]:
    """Per-step loop over ``inputs`` (each ``(N, n_in)``) through two SRM FC layers."""
    n = len(inputs)
    dtype, device = inputs[0].dtype, inputs[0].device
    eps = psp_kernel(n, p, dtype=dtype).to(device)
    eta = refractory_kernel(n, p, dtype=dtype).to(device)
    tau_pdf = float(p.tau_rho * p.theta)
    cur = [[], []]      # input currents of layer 1, 2 so far
    out = [[], []]      # spikes of layer 1, 2 so far
    for k in range(n):
        x = inputs[k]
        for layer, fc in enumerate((fc1, fc2)):
            cur[layer].append(fc(x))                       # the FC layer, this step only
            u = sum(eps[k - j] * cur[layer][j] for j in range(k + 1))
            u = u + sum((eta[k - j] * out[layer][j].detach() for j in range(k)),
                        torch.zeros_like(u))
            z = SlayerSpike.apply(u, float(p.theta), tau_pdf, float(p.scale_rho))
            out[layer].append(z)
            x = z
    return out[0], out[1]


def naive_forward(model: SRMFCBase, x: Tensor) -> ModelOutput:
    """The model's forward, step by step (see module docstring).

    Args:
        model: a ``hybrid_srm_fc``, ``tactile_snn`` or ``location_tactile_snn`` model.
        x: ``(N, L, C, T)`` 0/1 spikes.

    Returns:
        ModelOutput like ``model(x)``: ``scores``, ``branches`` (hybrid), ``spikes``
        (``'input'``, ``'tsrm.fc1'``, ``'tsrm.fc2'``, ``'lsrm.fc1'``, ``'lsrm.fc2'``) and
        ``extra`` ``{'o1', 'o2'}``.
    """
    if not isinstance(model, SRMFCBase):
        raise TypeError(f'naive_forward needs an SRM FC model, got {type(model).__name__}')
    model.check_input(x)
    n = x.shape[0]
    flat = x.reshape(n, model.n_sites, model.n_steps)                 # (N, L·C, T)
    spikes: dict[str, Tensor] = {'input': x}
    extra: dict[str, Tensor] = {}
    counts: dict[str, Tensor] = {}
    if model.USE_TIME:
        steps = [flat[:, :, t] for t in range(model.n_steps)]         # time order
        z1, o1 = _naive_two_layers(steps, model.tsrm.fc1, model.tsrm.fc2, model.p)
        spikes['tsrm.fc1'] = torch.stack(z1)
        spikes['tsrm.fc2'] = extra['o1'] = torch.stack(o1)
        counts['tsrm'] = extra['o1'].sum(0)
    if model.USE_LOCATION:
        order = model.site_order.tolist()
        sites = [flat[:, s, :] for s in order]                        # location order
        z1, o2 = _naive_two_layers(sites, model.lsrm.fc1, model.lsrm.fc2, model.p)
        inv = torch.argsort(model.site_order)
        spikes['lsrm.fc1'] = torch.stack(z1)[inv]
        spikes['lsrm.fc2'] = extra['o2'] = torch.stack(o2)[inv]
        counts['lsrm'] = extra['o2'].sum(0)
    scores = sum(counts.values())
    return ModelOutput(scores=scores, branches=counts if len(counts) > 1 else {},
                       spikes=spikes, extra=extra)


def naive_for(model: object) -> Callable[[Tensor], ModelOutput] | None:
    """The naive twin ``x -> naive_forward(model, x)`` of an SRM FC model, else None
    (the hook ``lsn_ros.bench.models`` looks for)."""
    if not isinstance(model, SRMFCBase):
        return None
    return lambda x: naive_forward(model, x)
