"""The synthetic NeuTouch-like sensor: the embedded default dataset (``lsn-ros synth``).

A physically plausible generator of raw tactile events for two NeuTouch fingertips
(39 taxels each, the TactileSGNet layout in mm, :func:`~lsn_ros.data.layout.neutouch`).
Each taxel l has a pressure signal :math:`p_l(t)` simulated on a fine time grid; the
sensor emits events by level crossing (like NeuTouch's ACES encoding): whenever
:math:`\\lfloor p_l/\\delta + o_l \\rfloor` steps up (down), one ON (OFF) event per level,
at a uniformly jittered time inside the step; plus Poisson noise events on every channel.
Everything is drawn from ``numpy.random.default_rng(seed)``: same seed, same bag.

**objects** (``docs/synthetic_sensor.md``): every class is an object with a contact
footprint (ellipse: centre, axes, orientation), a grip-force ramp time, a shear vector at
lift and a texture frequency at hold. A grasp: approach (no contact), *grasp* — the
footprint's pressure ramps up, its onset sweeping across the footprint along a direction
(contact rolls on), *lift* — the footprint shifts by the shear vector, *hold* — texture
vibration, *release*. Some classes come in **order pairs**: identical footprints,
forces, shear and texture, differing only in the direction the contact rolls on. Their
event counts per taxel have the same distribution, so a count-based (time-summed)
linear model cannot separate them, while the temporal order of taxel onsets can. Per
grasp: grip gain, footprint position/scale, timings, sweep speed, texture phase and
frequency, per-taxel gain are jittered; noise events are added.

**slip**: a 0.15 s hold window. *rotate*: from a random onset an angular pressure wave
runs around the pad centre (rotational slip, random direction and speed) over a random
sector. *stable*: at the same kind of onset, the same sector gets a grip-adjustment pulse
— the same taxels, the same amplitude, the same per-taxel event counts — but all at
once instead of in angular order. Both have tremor and noise events.

Class definitions come from ``class_seed`` (fixed by default), samples from ``seed``, so
bags of different seeds share their classes (train on one seed, test on another).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np

from msg_adapters.events import EVENT_DTYPE, make_events

from . import bags
from .binning import BinningConfig
from .layout import neutouch, SensorLayout

__all__ = ['make', 'ObjectsSpec', 'SlipSpec', 'Grasp', 'object_classes', 'generate_objects',
           'generate_slip', 'write_bag', 'binning_for', 'SYNTH_KEY', 'add_arguments', 'run',
           'OBJECT_NAMES', 'level_crossing_events']

S = 1_000_000_000
SYNTH_KEY = 'lsn_ros.synth'
T_BASE_NS = 1_700_000_000 * S
OBJECT_NAMES = ('bottle', 'can', 'box', 'sponge', 'ball', 'cup', 'tube', 'block', 'jar',
                'pen', 'mug', 'brush', 'egg', 'lemon', 'key', 'card', 'cork', 'tape',
                'dice', 'comb')


@dataclass(frozen=True)
class ObjectsSpec:
    """Objects task parameters (all times in s, lengths in mm, pressures in levels δ)."""

    n_classes: int = 10
    n_order_pairs: int = 3          # classes that differ only in contact order
    per_class: int = 20
    bin_duration_s: float = 0.02
    n_bins: int = 200               # window T·Δ = 4 s
    dt_s: float = 0.001             # simulation step
    delta: float = 0.02             # pressure per event level
    noise_hz: float = 1.0           # noise events per channel per second
    class_seed: int = 12345

    @property
    def bin_ns(self) -> int:
        return int(round(self.bin_duration_s * S))


@dataclass(frozen=True)
class SlipSpec:
    """Slip task parameters."""

    per_class: int = 50
    bin_duration_s: float = 0.001
    n_bins: int = 150               # window 0.15 s (VT-SNN slip selection)
    dt_s: float = 0.0001
    delta: float = 0.025
    noise_hz: float = 5.0

    @property
    def bin_ns(self) -> int:
        return int(round(self.bin_duration_s * S))


@dataclass
class Grasp:
    """One generated sample: events relative to the window start (ns) and its label."""

    events: np.ndarray
    label: str


def level_crossing_events(p: np.ndarray, dt_ns: int, delta: float,
                          rng: np.random.Generator) -> np.ndarray:
    """Events of a level-crossing sensor.

    Args:
        p: (L, K) pressure of L taxels on K steps of ``dt_ns``.
        delta: pressure per level.

    Returns:
        events with ``t`` in ns from the first step, sorted.
    """
    L = p.shape[0]
    offset = rng.random((L, 1))
    q = np.floor(p / delta + offset).astype(np.int64)
    dq = np.diff(q, axis=1)
    taxel, step = np.nonzero(dq)
    n = np.abs(dq[taxel, step])
    pol = (dq[taxel, step] > 0).astype(np.uint8)
    taxel, step, pol = np.repeat(taxel, n), np.repeat(step, n), np.repeat(pol, n)
    t = (step + 1).astype(np.int64) * dt_ns - (rng.random(step.shape[0]) * dt_ns).astype(
        np.int64)
    return make_events(t, taxel, pol)


def _noise_events(rng, L, C, window_ns, rate_hz):
    n = rng.poisson(rate_hz * L * C * window_ns / S)
    return make_events(rng.integers(0, window_ns, n), rng.integers(0, L, n),
                       rng.integers(0, C, n))


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


# --------------------------------------------------------------------- objects
@dataclass(frozen=True)
class ObjectClass:
    name: str
    centre: tuple[float, float]
    axes: tuple[float, float]
    angle: float
    ramp_s: float
    shear: tuple[float, float]
    texture_hz: float
    texture_amp: float       # in levels δ
    sweep_angle: float       # direction the contact rolls on (rad)
    order: int               # +1 / -1 (order pairs differ only here)
    force: float             # plateau pressure in levels δ


def object_classes(spec: ObjectsSpec = ObjectsSpec()) -> list[ObjectClass]:
    """The class table (from ``spec.class_seed`` only)."""
    if not 0 <= 2 * spec.n_order_pairs <= spec.n_classes:
        raise ValueError(f'n_order_pairs {spec.n_order_pairs} does not fit '
                         f'{spec.n_classes} classes')
    n_foot = spec.n_classes - spec.n_order_pairs
    if n_foot > len(OBJECT_NAMES):
        raise ValueError(f'at most {len(OBJECT_NAMES) + spec.n_order_pairs} classes')
    rng = np.random.default_rng(spec.class_seed)
    out = []
    for f in range(n_foot):
        base = dict(centre=(float(rng.uniform(-2.5, 2.5)), float(rng.uniform(-3, 3))),
                    axes=(float(rng.uniform(2.5, 7.0)), float(rng.uniform(2.0, 5.0))),
                    angle=float(rng.uniform(0, np.pi)), ramp_s=float(rng.uniform(0.2, 0.4)),
                    shear=tuple(float(v) for v in rng.normal(0, 1.0, 2)),
                    texture_hz=float(rng.uniform(12, 45)),
                    texture_amp=float(rng.uniform(0.8, 2.0)),
                    sweep_angle=float(rng.uniform(0, 2 * np.pi)),
                    force=float(rng.uniform(35, 60)))
        if f < spec.n_order_pairs:
            out.append(ObjectClass(name=f'{OBJECT_NAMES[f]}-a', order=+1, **base))
            out.append(ObjectClass(name=f'{OBJECT_NAMES[f]}-b', order=-1, **base))
        else:
            out.append(ObjectClass(name=OBJECT_NAMES[f], order=+1, **base))
    return out


def _footprint(xy, centre, axes, angle, soft=0.8):
    """Smooth ellipse indicator in [0, 1] for taxel positions xy (L, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    d = xy - np.asarray(centre)
    u = (d[:, 0] * c + d[:, 1] * s) / axes[0]
    v = (-d[:, 0] * s + d[:, 1] * c) / axes[1]
    r = np.sqrt(u * u + v * v)
    return 1.0 / (1.0 + np.exp((r - 1.0) * np.mean(axes) / soft))


def _sample_grid(spec: Any, layout: SensorLayout
                 ) -> tuple[int, int, np.ndarray, float, int, np.ndarray]:
    """What every generated sample starts from: L, taxels per finger, one pad's centred
    coordinates ``(tpf, 2)``, the window length (s), and the K simulation times ``(K,)``
    at ``spec.dt_s`` covering it."""
    tpf = layout.taxels_per_finger
    base_xy = layout.coords[:tpf] - layout.coords[:tpf].mean(axis=0)
    window_s = spec.n_bins * spec.bin_duration_s
    K = int(round(window_s / spec.dt_s)) + 1
    return layout.n_locations, tpf, base_xy, window_s, K, np.arange(K) * spec.dt_s


def _object_grasp(cls: ObjectClass, spec: ObjectsSpec, layout: SensorLayout,
                  rng: np.random.Generator) -> np.ndarray:
    L, tpf, base_xy, window_s, K, t = _sample_grid(spec, layout)
    gain = rng.normal(1.0, 0.12)
    t_grasp = rng.uniform(0.2, 0.5)
    sweep_s = 0.35 * rng.uniform(0.8, 1.2)
    ramp_s = cls.ramp_s * rng.uniform(0.85, 1.15)
    t_lift = t_grasp + sweep_s + ramp_s + rng.uniform(0.15, 0.3)
    lift_s = 0.25 * rng.uniform(0.8, 1.2)
    t_release = window_s - rng.uniform(0.35, 0.55)
    release_s = 0.2 * rng.uniform(0.8, 1.2)
    tex_hz = cls.texture_hz * rng.uniform(0.92, 1.08)
    p = np.zeros((L, K))
    for f in range(layout.fingers):
        xy = base_xy * (np.array([-1.0, 1.0]) if f == 1 else 1.0)   # opposing finger
        centre = np.asarray(cls.centre) + rng.normal(0, 0.6, 2)
        axes = np.asarray(cls.axes) * rng.uniform(0.92, 1.08)
        angle = cls.angle + rng.normal(0, 0.08)
        shear = np.asarray(cls.shear) * rng.uniform(0.8, 1.2)
        w0 = _footprint(xy, centre, axes, angle)
        w1 = _footprint(xy, centre + shear, axes, angle)
        # contact rolls on: onset delay along the sweep direction, across the footprint
        u = np.array([np.cos(cls.sweep_angle), np.sin(cls.sweep_angle)]) * cls.order
        proj = (xy - centre) @ u
        span = max(np.ptp(proj[w0 > 0.3]) if np.any(w0 > 0.3) else 1.0, 1e-6)
        onset = t_grasp + sweep_s * np.clip((proj - proj[w0 > 0.3].min()
                                             if np.any(w0 > 0.3) else proj) / span, 0, 1)
        force = _smoothstep((t[None, :] - onset[:, None]) / ramp_s)     # (39, K)
        shift = _smoothstep((t - t_lift) / lift_s)                       # (K,)
        release = 1.0 - _smoothstep((t - t_release) / release_s)
        w = w0[:, None] * (1 - shift)[None, :] + w1[:, None] * shift[None, :]
        hold = _smoothstep((t - t_lift - lift_s) / 0.1)
        tex = cls.texture_amp * np.sin(2 * np.pi * tex_hz * t + rng.uniform(0, 2 * np.pi))
        taxel_gain = rng.normal(1.0, 0.08, tpf)[:, None]
        pf = (cls.force * gain * w * force + tex[None, :] * hold[None, :] * w) * release
        p[f * tpf:(f + 1) * tpf] = pf * taxel_gain * spec.delta
    dt_ns = int(round(spec.dt_s * S))
    ev = level_crossing_events(p, dt_ns, spec.delta, rng)
    noise = _noise_events(rng, L, 2, spec.n_bins * spec.bin_ns, spec.noise_hz)
    return _finish(ev, noise, spec.n_bins * spec.bin_ns)


def _finish(ev, noise, window_ns):
    allev = np.concatenate([ev, noise])
    allev = allev[(allev['t'] >= 0) & (allev['t'] < window_ns)]
    return allev[np.argsort(allev['t'], kind='stable')]


def generate_objects(spec: ObjectsSpec = ObjectsSpec(), seed: int = 0,
                     layout: SensorLayout | None = None) -> list[Grasp]:
    """``spec.per_class`` grasps of each class, in a seeded random order."""
    layout = layout or neutouch(2)
    rng = np.random.default_rng(seed)
    classes = object_classes(spec)
    order = rng.permutation(np.repeat(np.arange(len(classes)), spec.per_class))
    return [Grasp(_object_grasp(classes[k], spec, layout, rng), classes[k].name)
            for k in order]


# ------------------------------------------------------------------------ slip
SLIP_CLASSES = ('stable', 'rotate')


def _slip_sample(rotate: bool, spec: SlipSpec, layout: SensorLayout,
                 rng: np.random.Generator) -> np.ndarray:
    L, tpf, base_xy, window_s, K, t = _sample_grid(spec, layout)
    onset = rng.uniform(0.005, 0.08)
    omega = rng.uniform(15.0, 35.0)                 # rad/s
    direction = rng.choice([-1.0, 1.0])
    phi0 = rng.uniform(0, 2 * np.pi)
    extent = omega * (window_s - onset)             # angle the wave sweeps in the window
    width = 0.3                                     # angular width of the wave (rad)
    amp = rng.uniform(30, 45)                       # levels δ
    p = np.zeros((L, K))
    for f in range(layout.fingers):
        xy = base_xy * (np.array([-1.0, 1.0]) if f == 1 else 1.0)
        r = np.hypot(xy[:, 0], xy[:, 1])
        phi = np.arctan2(xy[:, 1], xy[:, 0])
        radial = _smoothstep((r - 1.5) / 2.0)       # the wave lives off-centre
        # angle of each taxel along the sweep, from its start
        rel = np.mod(direction * (phi - phi0), 2 * np.pi)
        in_sector = rel <= extent
        if rotate:
            t_pass = onset + rel / omega            # the wave reaches the taxel then
        else:
            t_pass = onset + rng.normal(0, 0.002, tpf)  # all at once
        pulse_s = width / omega
        bump = np.exp(-0.5 * ((t[None, :] - t_pass[:, None]) / pulse_s) ** 2)
        pf = amp * radial[:, None] * in_sector[:, None] * bump
        # tremor: small smooth random fluctuations on every taxel (both classes)
        tremor = np.cumsum(rng.normal(0, 0.35, (tpf, K)), axis=1)
        tremor -= np.linspace(0, 1, K)[None, :] * tremor[:, -1:]
        pf = pf + 0.15 * tremor
        p[f * tpf:(f + 1) * tpf] = pf * rng.normal(1.0, 0.08, (tpf, 1)) * spec.delta
    ev = level_crossing_events(p, int(round(spec.dt_s * S)), spec.delta, rng)
    noise = _noise_events(rng, L, 2, spec.n_bins * spec.bin_ns, spec.noise_hz)
    return _finish(ev, noise, spec.n_bins * spec.bin_ns)


def generate_slip(spec: SlipSpec = SlipSpec(), seed: int = 0,
                  layout: SensorLayout | None = None) -> list[Grasp]:
    """``spec.per_class`` windows of each of ``stable`` / ``rotate``, seeded order."""
    layout = layout or neutouch(2)
    rng = np.random.default_rng(seed)
    order = rng.permutation(np.repeat([0, 1], spec.per_class))
    return [Grasp(_slip_sample(bool(k), spec, layout, rng), SLIP_CLASSES[k]) for k in order]


# -------------------------------------------------------------------- bags, CLI
def binning_for(task: str, spec=None) -> BinningConfig:
    """The binning the synthetic bags are meant for (VT-SNN rule, θ = 1, L = 78)."""
    spec = spec or (ObjectsSpec() if task == 'objects' else SlipSpec())
    return BinningConfig(spec.bin_duration_s, threshold=1, n_bins=spec.n_bins, n_taxels=78)


def write_bag(path: Path | str, grasps: Sequence[Grasp], *, window_ns: int,
              gap_ns: int = S // 2, storage: str = 'mcap', packet_ns: int = 10_000_000,
              meta: dict | None = None, layout: SensorLayout | None = None) -> Path:
    """One session bag: grasp i at ``T_BASE + i·(window + gap)``, label at its start,
    end marker at its end, packets per finger (live-replayable); ``meta`` (generator
    task, seed, spec, classes, binning) goes to custom_data ``SYNTH_KEY`` as JSON."""
    layout = layout or neutouch(2)
    custom = {SYNTH_KEY: json.dumps(meta, sort_keys=True)} if meta is not None else None
    with bags.EventBagWriter(path, storage=storage, layout=layout, packet_ns=packet_ns,
                             custom_data=custom) as w:
        t = T_BASE_NS
        parts = []
        for g in grasps:
            w.write_label(t, g.label)
            w.write_label(t + window_ns, '')
            ev = g.events.copy()
            ev['t'] += t
            parts.append(ev)
            t += window_ns + gap_ns
        w.write_events(np.concatenate(parts) if parts else np.zeros(0, EVENT_DTYPE))
    return Path(path)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--task', choices=('objects', 'slip'), required=True)
    parser.add_argument('--out', required=True, help='output folder; the bag is OUT/<task>')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--per-class', type=int, default=None,
                        help='samples per class (default: objects 20, slip 50)')
    parser.add_argument('--classes', type=int, default=10, help='objects: number of classes')
    parser.add_argument('--order-pairs', type=int, default=3,
                        help='objects: classes that differ only in contact order (pairs)')
    parser.add_argument('--n-bins', type=int, default=None, help='bins per window T')
    parser.add_argument('--storage', choices=bags.STORAGES, default='mcap')
    parser.add_argument('--name', default=None, help='bag name (default: the task)')


def make(task: str, out: Path | str, *, seed: int = 0, per_class: int | None = None,
         n_classes: int = 10, order_pairs: int = 3, n_bins: int | None = None,
         storage: str = 'mcap', name: str | None = None) -> Path:
    """Generate and write a synthetic bag ``out/<name or task>``; returns its path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if task == 'objects':
        kw = {'n_classes': n_classes, 'n_order_pairs': order_pairs}
        if per_class is not None:
            kw['per_class'] = per_class
        if n_bins is not None:
            kw['n_bins'] = n_bins
        spec = ObjectsSpec(**kw)
        grasps = generate_objects(spec, seed)
        classes = [c.name for c in object_classes(spec)]
    elif task == 'slip':
        kw = {}
        if per_class is not None:
            kw['per_class'] = per_class
        if n_bins is not None:
            kw['n_bins'] = n_bins
        spec = SlipSpec(**kw)
        grasps = generate_slip(spec, seed)
        classes = list(SLIP_CLASSES)
    else:
        raise ValueError(f"task must be 'objects' or 'slip', got {task!r}")
    meta = {'task': task, 'seed': seed, 'spec': asdict(spec), 'classes': classes,
            'binning': binning_for(task, spec).to_dict()}
    # packets: one per bin for objects (a 50 Hz sensor), 2 ms for slip (1 ms bins)
    packet_ns = spec.bin_ns if task == 'objects' else 2 * spec.bin_ns
    return write_bag(out / (name or task), grasps, window_ns=spec.n_bins * spec.bin_ns,
                     storage=storage, meta=meta, packet_ns=packet_ns)


def run(args: argparse.Namespace) -> int:
    try:
        path = make(args.task, args.out, seed=args.seed, per_class=args.per_class,
                    n_classes=args.classes, order_pairs=args.order_pairs, n_bins=args.n_bins,
                    storage=args.storage, name=args.name)
    except (ValueError, bags.BagError) as exc:
        print(f'lsn-ros synth: {exc}', file=sys.stderr)
        return 1
    print(path)
    return 0
