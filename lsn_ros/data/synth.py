r"""The synthetic NeuTouch-like sensor: the embedded default dataset (``lsn-ros synth``).

A physically plausible generator of raw tactile events for two NeuTouch fingertips
(39 taxels each, the TactileSGNet layout in mm, :func:`~lsn_ros.data.layout.neutouch`).
Each taxel l has a pressure signal :math:`p_l(t)` simulated on a fine time grid; the
sensor emits events by level crossing (like NeuTouch's ACES encoding): whenever
:math:`\lfloor p_l/\delta + o_l \rfloor` steps up (down), one ON (OFF) event per level,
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

**slip** (``docs/synthetic_sensor.md``): continuous grasp episodes (0.45-1 s) of a hold
(tremor, noise) until an event time, then to the episode's end either slip -- a
*rotational* (a lobed pressure pattern turning about the pad centre) or *translational*
(surface ridges sliding across the pad) travelling wave, label ``slip``, the event time
being the recorded onset -- or a stable disturbance at the same event rate, label
``stable``: *vibration* (all taxels in phase), *squeeze* (the contact breathes),
*regrasp* (release-and-press pulses, all taxels at once), felt by both fingers in step.
Speeds (slow / fast: temporal
frequency per taxel) and grasps (light / firm: footprint size, event rate) are drawn the
same way for both labels, and every disturbance is scaled to its drawn event rate
(level crossings = total variation / δ), so counting events cannot tell slip from a
stable disturbance; the spatio-temporal order of the events can.

Class definitions come from ``class_seed`` (fixed by default), samples from ``seed``, so
bags of different seeds share their classes (train on one seed, test on another).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, fields, replace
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
           'OBJECT_NAMES', 'level_crossing_events', 'SlipEpisode', 'SLIP_CLASSES',
           'SLIP_KINDS', 'STABLE_KINDS', 'SPEEDS', 'GRASPS', 'write_slip_bag',
           'episode_records']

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


def _sample_grid(spec: ObjectsSpec | SlipSpec, layout: SensorLayout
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
#: class names of the slip task (two classes; the kind is metadata, not a class)
SLIP_CLASSES = ('stable', 'slip')
#: what happens after an episode's event time: slip kinds (label ``slip``) and stable
#: kinds at the same event rate (label ``stable``)
SLIP_KINDS = ('rotational', 'translational')
STABLE_KINDS = ('vibration', 'squeeze', 'regrasp')
SPEEDS = ('slow', 'fast')
GRASPS = ('light', 'firm')


@dataclass(frozen=True)
class SlipSpec:
    """Slip task parameters (times in s, rates in events/s, pressures in levels δ).

    Every episode is a continuous recording of a grasp already holding the object: a
    quiet hold (tremor, noise) until an *event time* ``t_e``, then until the episode's end
    either slip (``slip``: rotational or translational, the recorded onset is ``t_e``) or
    a stable disturbance (``stable``: vibration, squeeze, regrasp) whose event rate is
    drawn from the same distribution. ``t_e`` lies at least ``margin_s`` after the start
    and before the end, so a training window of ``n_bins`` bins from the episode start
    is pure hold and one from ``t_e`` is pure slip / pure disturbance.
    """

    per_class: int = 50             # episodes with slip, and stable episodes
    bin_duration_s: float = 0.001
    n_bins: int = 150               # training window 0.15 s (VT-SNN slip selection)
    dt_s: float = 0.0002            # simulation step
    delta: float = 0.025
    noise_hz: float = 5.0           # noise events per channel per second
    episode_s: tuple[float, float] = (0.45, 1.0)
    margin_s: float = 0.2           # t_e at least this far from both episode ends
    gap_s: float = 0.5              # silence between episodes in a bag (> gap_reset_s)
    #: event rate of the disturbance / slip (both classes), events/s, by grasp
    rate_hz: tuple[tuple[float, float], tuple[float, float]] = ((6000.0, 11000.0),
                                                                (10000.0, 18000.0))
    #: temporal frequency at each taxel (Hz), by speed (both classes)
    freq_hz: tuple[tuple[float, float], tuple[float, float]] = ((4.0, 10.0), (12.0, 30.0))
    #: domain randomisation: the sensor's characteristics drawn per episode from these
    #: ranges (None: the nominal sensor above, every episode alike)
    sensor: 'SensorRanges | None' = None

    @property
    def bin_ns(self) -> int:
        return int(round(self.bin_duration_s * S))


@dataclass(frozen=True)
class SensorRanges:
    """Ranges ``(lo, hi)`` of the sensor characteristics a randomised slip episode
    draws (uniformly; ``lo == hi`` fixes one: a *corner*). The nominal sensor of
    :class:`SlipSpec` is :data:`NOMINAL`.

    Attributes:
        rate_scale: multiplies the drawn event rate of the disturbance / slip.
        freq_scale: multiplies the drawn temporal frequency (motion speed).
        noise_hz: background noise events per channel per second.
        sensitivity: multiplies the whole pressure signal before level crossing (hold
            tremor included): events per pressure change.
        dead_frac: share of taxels that never fire (dead spots).
        hot_frac: share of taxels with hot-spot noise at ``hot_hz`` per channel.
        hot_hz: noise rate of a hot taxel, events per channel per second.
        gain_sd: spread (standard deviation) of the per-taxel gain around 1.
        jitter_ms: standard deviation of each event's timing jitter (ms).
        force_scale: grasp force: multiplies the footprint size and the hold tremor.
    """

    rate_scale: tuple[float, float] = (1.0, 1.0)
    freq_scale: tuple[float, float] = (1.0, 1.0)
    noise_hz: tuple[float, float] = (5.0, 5.0)
    sensitivity: tuple[float, float] = (1.0, 1.0)
    dead_frac: tuple[float, float] = (0.0, 0.0)
    hot_frac: tuple[float, float] = (0.0, 0.0)
    hot_hz: tuple[float, float] = (200.0, 200.0)
    gain_sd: tuple[float, float] = (0.08, 0.08)
    jitter_ms: tuple[float, float] = (0.0, 0.0)
    force_scale: tuple[float, float] = (1.0, 1.0)

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """One episode's characteristics (a fixed number of draws from ``rng``)."""
        return {f.name: float(rng.uniform(*getattr(self, f.name))) for f in fields(self)}

    def corner(self, **fixed: float) -> 'SensorRanges':
        """These ranges with some characteristics fixed at one value each."""
        return replace(self, **{k: (float(v), float(v)) for k, v in fixed.items()})


#: the nominal sensor (every range a single value: what ``SlipSpec(sensor=None)`` is)
NOMINAL = SensorRanges()
#: moderate ranges around the nominal sensor
MODERATE = SensorRanges(rate_scale=(0.5, 1.6), freq_scale=(0.6, 1.4), noise_hz=(0.0, 20.0),
                        sensitivity=(0.7, 1.4), dead_frac=(0.0, 0.1), hot_frac=(0.0, 0.03),
                        hot_hz=(50.0, 200.0), gain_sd=(0.0, 0.2), jitter_ms=(0.0, 0.5),
                        force_scale=(0.8, 1.2))
#: MODERATE with its weak-signal ends widened: event rate down to 0.3, sensitivity down to
#: 0.5, grasp force down to 0.6 (docs/synthetic_sensor.md)
MODERATE_WEAK = replace(MODERATE, rate_scale=(0.3, 1.6), sensitivity=(0.5, 1.4),
                        force_scale=(0.6, 1.2))
#: wider ranges in every characteristic (docs/synthetic_sensor.md)
RANDOMISED = SensorRanges(rate_scale=(0.35, 2.0), freq_scale=(0.4, 1.6),
                          noise_hz=(0.0, 40.0), sensitivity=(0.6, 1.6),
                          dead_frac=(0.0, 0.15), hot_frac=(0.0, 0.05),
                          hot_hz=(50.0, 400.0), gain_sd=(0.0, 0.3), jitter_ms=(0.0, 1.0),
                          force_scale=(0.75, 1.3))


@dataclass
class SlipEpisode:
    """One continuous grasp recording.

    Attributes:
        events: ``EVENT_DTYPE``, ``t`` in ns from the episode start, sorted.
        label: ``'slip'`` or ``'stable'``.
        kind: one of :data:`SLIP_KINDS` (slip) or :data:`STABLE_KINDS` (stable).
        speed: ``'slow'`` / ``'fast'``; grasp: ``'light'`` / ``'firm'``.
        duration_ns: episode length.
        event_ns: when the slip / the disturbance starts (from the episode start).
        rate_hz: the drawn event rate of the disturbance / slip.
    """

    events: np.ndarray
    label: str
    kind: str
    speed: str
    grasp: str
    duration_ns: int
    event_ns: int
    rate_hz: float
    #: the drawn sensor characteristics (:meth:`SensorRanges.draw`); None: nominal
    sensor: dict[str, float] | None = None

    @property
    def onset_ns(self) -> int | None:
        """The slip onset (from the episode start); None for a stable episode."""
        return self.event_ns if self.label == 'slip' else None


def _pattern(kind: str, xy: np.ndarray, t: np.ndarray, f_hz: float,
             rng: np.random.Generator) -> np.ndarray:
    """Zero-mean dynamic pressure ``(taxels, K)`` of one kind at temporal frequency
    ``f_hz`` (each taxel oscillates at about f): travelling for slip, in place for the
    stable kinds. Amplitude is arbitrary (normalised later to the event rate)."""
    r = np.hypot(xy[:, 0], xy[:, 1])
    phi = np.arctan2(xy[:, 1], xy[:, 0])
    psi = rng.uniform(0, 2 * np.pi)
    w = 2 * np.pi * f_hz
    if kind == 'rotational':             # m-lobed pattern rotating about the pad centre
        m = int(rng.integers(1, 4))
        direction = rng.choice([-1.0, 1.0])
        radial = _smoothstep((r - 0.8) / 2.0)
        return radial[:, None] * np.cos(m * phi[:, None] - direction * w * t[None, :] + psi)
    if kind == 'translational':          # surface ridges sliding across the pad
        lam = rng.uniform(3.0, 6.0)      # mm
        a = rng.uniform(0, 2 * np.pi)
        x = xy @ np.array([np.cos(a), np.sin(a)])
        return np.cos(2 * np.pi * x[:, None] / lam - w * t[None, :] + psi)
    if kind == 'vibration':              # every taxel in phase
        return np.cos(w * t + psi)[None, :].repeat(xy.shape[0], 0)
    if kind == 'squeeze':                # the contact breathes: radius and force
        s = 1.0 + 0.3 * np.sin(w * t + psi)
        prof = 1.0 / (1.0 + np.exp((r[:, None] / 4.0 - s[None, :]) * 4.0))
        return prof - prof.mean(1, keepdims=True)
    if kind == 'regrasp':                # release-and-press pulses, all taxels at once
        n = int(np.ceil((t[-1] - t[0]) * f_hz)) + 2
        times = t[0] + np.cumsum(rng.uniform(0.7, 1.3, n)) / f_hz - 0.5 / f_hz
        width = 0.18 / f_hz
        d = np.exp(-0.5 * ((t[None, :] - times[:, None]) / width) ** 2).sum(0)
        return -(d - d.mean())[None, :].repeat(xy.shape[0], 0)
    raise ValueError(f'unknown slip kind {kind!r}')


def _slip_episode(label: str, kind: str, speed: str, grasp: str, spec: SlipSpec,
                  layout: SensorLayout, rng: np.random.Generator) -> SlipEpisode:
    tpf = layout.taxels_per_finger
    L = layout.n_locations
    base_xy = layout.coords[:tpf] - layout.coords[:tpf].mean(axis=0)
    drawn = spec.sensor.draw(rng) if spec.sensor is not None else None
    d = drawn or {}
    dur = rng.uniform(*spec.episode_s)
    dur = max(dur, 2 * spec.margin_s + spec.dt_s)
    t_e = rng.uniform(spec.margin_s, dur - spec.margin_s)
    K = int(round(dur / spec.dt_s)) + 1
    t = np.arange(K) * spec.dt_s
    g = GRASPS.index(grasp)
    rate = rng.uniform(*spec.rate_hz[g]) * d.get('rate_scale', 1.0)
    f_hz = rng.uniform(*spec.freq_hz[SPEEDS.index(speed)]) * d.get('freq_scale', 1.0)
    force = d.get('force_scale', 1.0)
    ramp = rng.uniform(0.004, 0.015)
    env = _smoothstep((t - t_e) / ramp)                         # (K,)
    post = t >= t_e
    firm = grasp == 'firm'
    dyn = np.zeros((L, K))
    tremor = np.zeros((L, K))
    # a stable disturbance is one object-level motion that both fingers feel in step
    # (same phase, same pulses); each finger sees its own slip pattern
    shared = int(rng.integers(1 << 62))
    for f in range(layout.fingers):
        xy = base_xy * (np.array([-1.0, 1.0]) if f == 1 else 1.0)  # opposing finger
        centre = rng.normal(0, 0.8, 2)
        axes = np.array([rng.uniform(3.5, 5.5), rng.uniform(3.0, 4.5)]) * \
            (1.2 if firm else 0.9) * force
        foot = _footprint(xy, centre, axes, rng.uniform(0, np.pi))
        pat = _pattern(kind, xy - centre, t, f_hz,
                       rng if kind in SLIP_KINDS else np.random.default_rng(shared))
        sl = slice(f * tpf, (f + 1) * tpf)
        dyn[sl] = foot[:, None] * pat * env[None, :]
        # tremor of the hold (both classes, everywhere): small smooth random walks
        walk = np.cumsum(rng.normal(0, 0.35, (tpf, K)), axis=1)
        walk -= np.linspace(0, 1, K)[None, :] * walk[:, -1:]
        tremor[sl] = (0.05 if firm else 0.035) * force * walk * foot[:, None]
    # the disturbance's amplitude gives exactly `rate` level crossings per second
    # (events of a level-crossing sensor = total variation / δ)
    tv = np.abs(np.diff(dyn[:, post], axis=1)).sum()
    dyn *= rate * (dur - t_e) / max(tv, 1e-12)
    gain = rng.normal(1.0, d.get('gain_sd', 0.08), (L, 1))
    p = (dyn + tremor) * gain * spec.delta * d.get('sensitivity', 1.0)
    ev = level_crossing_events(p, int(round(spec.dt_s * S)), spec.delta, rng)
    dur_ns = int(round(dur * S))
    noise = _noise_events(rng, L, 2, dur_ns, d.get('noise_hz', spec.noise_hz))
    if drawn is not None:
        ev, noise = _sensor_defects(ev, noise, drawn, L, dur_ns, rng)
    return SlipEpisode(_finish(ev, noise, dur_ns), label, kind, speed, grasp, dur_ns,
                       int(round(t_e * S)), float(rate), drawn)


def _sensor_defects(ev: np.ndarray, noise: np.ndarray, d: dict[str, float], L: int,
                    dur_ns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Timing jitter, hot-spot noise and dead spots of a randomised sensor ``d``."""
    ev = ev.copy()
    ev['t'] += np.round(rng.normal(0.0, d['jitter_ms'] * 1e6, len(ev))).astype(np.int64)
    hot = np.flatnonzero(rng.random(L) < d['hot_frac'])
    if hot.size:
        n = rng.poisson(d['hot_hz'] * hot.size * 2 * dur_ns / S)
        noise = np.concatenate([noise, make_events(rng.integers(0, dur_ns, n),
                                                   rng.choice(hot, n),
                                                   rng.integers(0, 2, n))])
    dead = rng.random(L) < d['dead_frac']
    if dead.any():
        ev, noise = ev[~dead[ev['taxel']]], noise[~dead[noise['taxel']]]
    return ev, noise


def generate_slip(spec: SlipSpec = SlipSpec(), seed: int = 0,
                  layout: SensorLayout | None = None) -> list[SlipEpisode]:
    """``spec.per_class`` slip episodes and as many stable ones, in a seeded order; kinds,
    speeds and grasps are dealt evenly (cycled) within each class before shuffling."""
    window_s = spec.n_bins * spec.bin_duration_s
    if spec.margin_s < window_s - 1e-12 or 2 * spec.margin_s > spec.episode_s[0]:
        raise ValueError(f'SlipSpec: margin_s {spec.margin_s} must cover a training window '
                         f'(n_bins x bin = {window_s:g} s) and fit twice into the shortest '
                         f'episode ({spec.episode_s[0]} s)')
    layout = layout or neutouch(2)
    rng = np.random.default_rng(seed)
    plan = []
    for label, kinds in (('slip', SLIP_KINDS), ('stable', STABLE_KINDS)):
        combos = [(k, s, g) for k in kinds for s in SPEEDS for g in GRASPS]
        start = int(rng.integers(len(combos)))
        plan += [(label, *combos[(start + i) % len(combos)]) for i in range(spec.per_class)]
    order = rng.permutation(len(plan))
    return [_slip_episode(*plan[i], spec, layout, rng) for i in order]


def episode_records(episodes: Sequence[SlipEpisode], *, t0_ns: int = T_BASE_NS,
                    gap_ns: int = S // 2) -> list[dict[str, Any]]:
    """Where each episode lies in a bag written by :func:`write_slip_bag` (absolute ns):
    ``start_ns``, ``end_ns``, ``event_ns``, ``onset_ns`` (None for stable), ``label``,
    ``kind``, ``speed``, ``grasp``, ``rate_hz``."""
    out, t = [], int(t0_ns)
    for e in episodes:
        out.append({'start_ns': t, 'end_ns': t + e.duration_ns, 'event_ns': t + e.event_ns,
                    'onset_ns': None if e.onset_ns is None else t + e.onset_ns,
                    'label': e.label, 'kind': e.kind, 'speed': e.speed, 'grasp': e.grasp,
                    'rate_hz': round(e.rate_hz, 1),
                    **({} if e.sensor is None else
                       {'sensor': {k: round(v, 4) for k, v in e.sensor.items()}})})
        t += e.duration_ns + int(gap_ns)
    return out


def write_slip_bag(path: Path | str, episodes: Sequence[SlipEpisode], *,
                   gap_ns: int = S // 2, storage: str = 'mcap', packet_ns: int = 2_000_000,
                   meta: dict | None = None, layout: SensorLayout | None = None,
                   frame_id: str | None = None) -> Path:
    """One session bag of episodes, ``gap_ns`` of silence apart, by the label convention:
    ``stable`` at each episode's start, at its event time ``slip`` (the slip onset) or
    ``stable`` again (the disturbance starts), an end marker at its end. The episodes'
    kinds etc. (:func:`episode_records`) go to ``custom_data`` ``bags.EPISODES_KEY``.
    ``frame_id``: packets of global taxels in this frame (a driver's TF frame) instead of
    per-finger packets (``bags.EventBagWriter``)."""
    layout = layout or neutouch(2)
    recs = episode_records(episodes, gap_ns=gap_ns)
    custom = {bags.EPISODES_KEY: json.dumps(recs)}
    if meta is not None:
        custom[SYNTH_KEY] = json.dumps(meta, sort_keys=True)
    with bags.EventBagWriter(path, storage=storage, layout=layout, packet_ns=packet_ns,
                             custom_data=custom, frame_id=frame_id) as w:
        parts = []
        for e, r in zip(episodes, recs):
            w.write_label(r['start_ns'], 'stable')
            w.write_label(r['event_ns'], e.label)
            w.write_label(r['end_ns'], '')
            ev = e.events.copy()
            ev['t'] += r['start_ns']
            parts.append(ev)
        w.write_events(np.concatenate(parts) if parts else np.zeros(0, EVENT_DTYPE))
    return Path(path)


# -------------------------------------------------------------------- bags, CLI
def binning_for(task: str, spec: ObjectsSpec | SlipSpec | None = None) -> BinningConfig:
    """The binning the synthetic bags are meant for (L = 78; as ``lsn-ros train``: objects
    θ = 1, the VT-SNN object rule; slip θ = 0, VT-SNN's slip preprocessing)."""
    spec = spec or (ObjectsSpec() if task == 'objects' else SlipSpec())
    return BinningConfig(spec.bin_duration_s, threshold=1 if task == 'objects' else 0,
                         n_bins=spec.n_bins, n_taxels=78)


def write_bag(path: Path | str, grasps: Sequence[Grasp], *, window_ns: int,
              gap_ns: int = S // 2, storage: str = 'mcap', packet_ns: int = 10_000_000,
              meta: dict | None = None, layout: SensorLayout | None = None,
              frame_id: str | None = None) -> Path:
    """One session bag: grasp i at ``T_BASE + i·(window + gap)``, label at its start,
    end marker at its end, packets per finger (live-replayable; or, with ``frame_id``,
    packets of global taxels in that frame, as a driver publishing in its TF frame);
    ``meta`` (generator task, seed, spec, classes, binning) goes to custom_data
    ``SYNTH_KEY`` as JSON."""
    if any(isinstance(g, SlipEpisode) for g in grasps):
        raise TypeError('slip episodes are continuous recordings of their own length: '
                        'write them with write_slip_bag')
    layout = layout or neutouch(2)
    custom = {SYNTH_KEY: json.dumps(meta, sort_keys=True)} if meta is not None else None
    with bags.EventBagWriter(path, storage=storage, layout=layout, packet_ns=packet_ns,
                             custom_data=custom, frame_id=frame_id) as w:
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
    parser.add_argument('--frame-id', default=None, metavar='FRAME',
                        help='write both fingers\' taxels (global indices 0..77) in one '
                             'packet stream in this header.frame_id, as a driver publishing '
                             'in its TF frame does (e.g. tactile_sensor_link; readers then '
                             'need --global-frames FRAME); default: per-finger packets in '
                             'frames finger0 / finger1')


def make(task: str, out: Path | str, *, seed: int = 0, per_class: int | None = None,
         n_classes: int = 10, order_pairs: int = 3, n_bins: int | None = None,
         storage: str = 'mcap', name: str | None = None,
         frame_id: str | None = None) -> Path:
    """Generate and write a synthetic bag ``out/<name or task>``; returns its path
    (``frame_id``: see :func:`write_bag`)."""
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
        episodes = generate_slip(spec, seed)
        meta = {'task': task, 'seed': seed, 'spec': asdict(spec),
                'classes': list(SLIP_CLASSES), 'kinds': {'slip': list(SLIP_KINDS),
                                                         'stable': list(STABLE_KINDS)},
                'binning': binning_for(task, spec).to_dict()}
        return write_slip_bag(out / (name or task), episodes, gap_ns=int(spec.gap_s * S),
                              storage=storage, meta=meta, packet_ns=2 * spec.bin_ns,
                              frame_id=frame_id)
    else:
        raise ValueError(f"task must be 'objects' or 'slip', got {task!r}")
    meta = {'task': task, 'seed': seed, 'spec': asdict(spec), 'classes': classes,
            'binning': binning_for(task, spec).to_dict()}
    # packets: one per bin (a 50 Hz sensor)
    return write_bag(out / (name or task), grasps, window_ns=spec.n_bins * spec.bin_ns,
                     storage=storage, meta=meta, packet_ns=spec.bin_ns, frame_id=frame_id)


def run(args: argparse.Namespace) -> int:
    try:
        path = make(args.task, args.out, seed=args.seed, per_class=args.per_class,
                    n_classes=args.classes, order_pairs=args.order_pairs, n_bins=args.n_bins,
                    storage=args.storage, name=args.name, frame_id=args.frame_id)
    except (ValueError, bags.BagError) as exc:
        print(f'lsn-ros synth: {exc}', file=sys.stderr)
        return 1
    print(path)
    return 0
