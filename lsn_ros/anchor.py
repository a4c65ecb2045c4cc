"""The strong linear anchor: the model a practitioner would try first.

Standardised (log-)counts per (taxel, polarity) in k equal time chunks, multinomial
logistic regression fitted to convergence (L-BFGS, scikit-learn). k, log-or-not and C are
chosen on a stratified validation split carved from the training part it is given (never
the test split), then the chosen configuration is refitted on the whole training part.

The result is a :class:`lsn_ros.snn.baselines.LinearAnchor` (registry name ``anchor``), a
``TactileModel`` like every other: it checkpoints, evaluates and streams the same way.
``lsn-ros crossval --model anchor`` and ``lsn-ros train --model anchor`` call
:func:`fit_anchor` instead of the epoch loop (``LinearAnchor.CLOSED_FORM``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Any, Sequence
import warnings

import numpy as np
import torch

from .snn.baselines import LinearAnchor

#: the validation grid
DEFAULT_GRID: dict[str, tuple[Any, ...]] = {
    'n_chunks': (1, 5, 10, 25), 'C': (0.01, 0.1, 1.0, 10.0), 'log': (True, False)}
#: L-BFGS iterations (fitted to convergence: a fit that hits the cap is reported)
MAX_ITER = 5000
TOL = 1e-6


@dataclass
class AnchorFit:
    """What :func:`fit_anchor` did.

    Attributes:
        chosen: ``{'n_chunks', 'log', 'C'}`` picked on validation.
        val_accuracy: validation accuracy of the chosen configuration.
        grid: one row per configuration tried: ``n_chunks``, ``log``, ``C``,
            ``val_acc``, ``val_loss`` (mean log-loss), ``n_iter``.
        n_train, n_val: sizes of the carved training / validation parts.
        n_iter: L-BFGS iterations of the final refit; ``converged`` whether it stopped
            before ``MAX_ITER``.
        fit_time_s: wall time of the whole selection + refit.
    """

    chosen: dict[str, Any]
    val_accuracy: float
    grid: list[dict[str, Any]] = field(default_factory=list)
    n_train: int = 0
    n_val: int = 0
    n_iter: int = 0
    converged: bool = True
    fit_time_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {'chosen': self.chosen, 'val_accuracy': self.val_accuracy, 'grid': self.grid,
                'n_train': self.n_train, 'n_val': self.n_val, 'n_iter': self.n_iter,
                'converged': self.converged, 'fit_time_s': self.fit_time_s}


def _features(x: torch.Tensor, n_chunks: int, log: bool) -> np.ndarray:
    L, C, T = x.shape[1:]
    probe = LinearAnchor(n_locations=L, n_channels=C, n_steps=T, n_classes=2,
                         n_chunks=n_chunks, log=log)
    out = [probe.raw_features(x[s:s + 256].float()) for s in range(0, len(x), 256)]
    return torch.cat(out).double().numpy()


def _standardise(f_tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu = f_tr.mean(0)
    sd = f_tr.std(0)
    sd[sd <= 0] = 1.0
    return mu, sd


def _logreg(C: float, seed: int) -> Any:
    from sklearn.linear_model import LogisticRegression
    return LogisticRegression(C=float(C), solver='lbfgs', max_iter=MAX_ITER, tol=TOL,
                              random_state=int(seed))


def _fit(f: np.ndarray, y: np.ndarray, C: float, seed: int) -> tuple[Any, int, bool]:
    from sklearn.exceptions import ConvergenceWarning
    clf = _logreg(C, seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', ConvergenceWarning)
        clf.fit(f, y)
    n_iter = int(np.max(clf.n_iter_))
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    return clf, n_iter, converged


def fit_anchor(train: Any, *, n_classes: int | None = None, val_frac: float = 0.2,
               seed: int = 0, grid: dict[str, Sequence[Any]] | None = None,
               threads: int | None = 1) -> tuple[LinearAnchor, AnchorFit]:
    """Pick (k, log, C) on a validation split of ``train`` and refit on all of ``train``.

    Args:
        train: a ``TensorSet`` (``x (S, L, C, T)``, ``y (S,)``) — the training part only.
        n_classes: K (default ``len(train.classes)`` or ``max(y) + 1``).
        val_frac: stratified validation fraction carved from ``train``
            (:func:`lsn_ros.datasets.carve_validation`, seeded by ``seed``).
        seed: seeds the carve (and sklearn's ``random_state``, unused by L-BFGS).
        grid: ``{'n_chunks': [...], 'C': [...], 'log': [...]}`` (default
            :data:`DEFAULT_GRID`); a grid of one point skips nothing but the choice.
        threads: BLAS threads during the fits (``None``: leave as is).

    Returns:
        ``(model, fit)``: the fitted :class:`LinearAnchor` (eval mode) and the
        :class:`AnchorFit` record. Ties in validation accuracy go to the lower validation
        log-loss.
    """
    from .datasets import carve_validation
    t0 = time.perf_counter()
    g = {**DEFAULT_GRID, **(grid or {})}
    x, y = train.x, train.y.numpy()
    K = int(n_classes or (len(train.classes) if getattr(train, 'classes', None) else
                          int(y.max()) + 1))
    L, C, T = x.shape[1:]
    tr_idx, va_idx = carve_validation(y, val_frac, seed)
    if len(va_idx) == 0:
        raise ValueError('fit_anchor: the training part is too small to carve a validation '
                         'split (need at least 2 samples of a class)')
    limits = _thread_limits(threads)
    rows: list[dict[str, Any]] = []
    with limits:
        from sklearn.metrics import log_loss
        for k in g['n_chunks']:
            for lg in g['log']:
                f = _features(x, int(k), bool(lg))
                mu, sd = _standardise(f[tr_idx])
                f_tr, f_va = (f[tr_idx] - mu) / sd, (f[va_idx] - mu) / sd
                for c in g['C']:
                    clf, n_iter, conv = _fit(f_tr, y[tr_idx], float(c), seed)
                    proba = clf.predict_proba(f_va)
                    acc = float((clf.classes_[proba.argmax(1)] == y[va_idx]).mean())
                    rows.append({'n_chunks': min(int(k), T), 'log': bool(lg), 'C': float(c),
                                 'val_acc': acc,
                                 'val_loss': float(log_loss(y[va_idx], proba,
                                                            labels=clf.classes_)),
                                 'n_iter': n_iter, 'converged': conv})
        best = max(rows, key=lambda r: (r['val_acc'], -r['val_loss']))
        chosen = {'n_chunks': best['n_chunks'], 'log': best['log'], 'C': best['C']}
        model = LinearAnchor(n_locations=L, n_channels=C, n_steps=T, n_classes=K,
                             n_chunks=chosen['n_chunks'], log=chosen['log'])
        f = _features(x, chosen['n_chunks'], chosen['log'])
        mu, sd = _standardise(f)
        clf, n_iter, conv = _fit((f - mu) / sd, y, chosen['C'], seed)
    load_sklearn(model, clf, mu, sd)
    return model, AnchorFit(chosen=chosen, val_accuracy=best['val_acc'], grid=rows,
                            n_train=len(tr_idx), n_val=len(va_idx), n_iter=n_iter,
                            converged=conv, fit_time_s=time.perf_counter() - t0)


@torch.no_grad()
def load_sklearn(model: LinearAnchor, clf: Any, mu: np.ndarray, sd: np.ndarray) -> None:
    """Copy a fitted sklearn ``LogisticRegression`` and the standardisation into
    ``model`` (classes absent from the training data get logit ``-inf``-like bias)."""
    K, d = model.n_classes, model.linear.in_features
    coef, icpt = np.asarray(clf.coef_), np.asarray(clf.intercept_)
    classes = np.asarray(clf.classes_).astype(int)
    if coef.shape[0] == 1 and len(classes) == 2:  # binary: sklearn keeps one row
        coef = np.concatenate([-coef / 2, coef / 2])
        icpt = np.concatenate([-icpt / 2, icpt / 2])
    w = torch.zeros(K, d, dtype=torch.float64)
    b = torch.full((K,), -1e4, dtype=torch.float64)
    w[classes] = torch.from_numpy(coef)
    b[classes] = torch.from_numpy(icpt)
    model.linear.weight.copy_(w.float())
    model.linear.bias.copy_(b.float())
    model.set_standardisation(torch.from_numpy(mu).float(), torch.from_numpy(sd).float())
    model.eval()


class _NoLimit:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> None:
        return None


def _thread_limits(threads: int | None) -> Any:
    if threads is None:
        return _NoLimit()
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=int(threads))
