"""What happened in a recorded flight, for people: true interactions, confirmed detections,
gripper transitions, latencies; and a PNG figure of the signals.

Works on the arrays of :func:`hdi_detector.rosio.bag.read_bag` (demo bags, generated bags, or a real
vehicle's bags with the same topics).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdi_detector.rosio.bag import TopicArrays
from hdi_detector.interactions import Interaction
from hdi_detector.learning.metrics import true_events

GRIPPER_STATE_NAMES = ('carrying', 'holding', 'releasing', 'released', 'empty', 'fault')


@dataclass(frozen=True)
class Segment:
    """A run of one non-NONE class over time [s] (first to last labelled sample)."""

    interaction: Interaction
    start_s: float
    end_s: float


def label_segments(stamp_s: np.ndarray, labels: np.ndarray) -> list[Segment]:
    """Runs of equal, non-NONE labels (the evaluation's true events, as Interaction values)."""
    if len(labels) == 0:
        return []
    return [Segment(Interaction(ev.interaction), ev.start_s, ev.end_s)
            for ev in true_events(np.asarray(stamp_s, dtype=np.float64), np.asarray(labels, dtype=np.int64))]


@dataclass
class Timeline:
    """Events of one flight and the handover figures derived from them."""

    true_events: list[Segment] = field(default_factory=list)
    confirmed: list[tuple[float, Interaction]] = field(default_factory=list)
    gripper: list[tuple[float, str]] = field(default_factory=list)
    releases_s: list[float] = field(default_factory=list)
    first_release_command_s: float | None = None
    duration_s: float = 0.0

    @property
    def pull_events(self) -> list[Segment]:
        """True pulls."""
        return [s for s in self.true_events if s.interaction == Interaction.PULL]

    def detection_latency_s(self, event: Segment, slack_s: float = 1.0) -> float | None:
        """Time from the event's onset to the first confirmed detection of its class, if any."""
        hits = [t for t, c in self.confirmed if c == event.interaction and event.start_s <= t <= event.end_s + slack_s]
        return hits[0] - event.start_s if hits else None


def build_timeline(data: dict[str, TopicArrays]) -> Timeline:
    """Extract the timeline from a read bag (missing topics give empty parts)."""
    tl = Timeline()
    stamps = [t.stamp_s[-1] - t.stamp_s[0] for t in data.values() if len(t)]
    tl.duration_s = float(max(stamps)) if stamps else 0.0
    if 'ground_truth/interaction' in data and len(data['ground_truth/interaction']):
        lab = data['ground_truth/interaction']
        tl.true_events = label_segments(lab.stamp_s, lab['interaction'])
    if 'detection' in data and len(data['detection']):
        det = data['detection']
        conf = np.asarray(det['confirmed'], dtype=bool)
        cls = np.asarray(det['interaction'], dtype=np.int64)
        prev_conf = np.concatenate([[False], conf[:-1]])
        prev_cls = np.concatenate([[-1], cls[:-1]])
        onsets = np.flatnonzero(conf & (~prev_conf | (cls != prev_cls)))
        tl.confirmed = [(float(det.stamp_s[k]), Interaction(int(cls[k]))) for k in onsets]
    if 'gripper/state' in data and len(data['gripper/state']):
        gs = data['gripper/state']
        st = np.asarray(gs['state'], dtype=np.int64)
        change = np.concatenate([[0], np.flatnonzero(np.diff(st)) + 1])
        tl.gripper = [(float(gs.stamp_s[k]), GRIPPER_STATE_NAMES[st[k]] if st[k] < len(GRIPPER_STATE_NAMES)
                       else str(st[k])) for k in change]
        tl.releases_s = [t for t, name in tl.gripper if name == 'released']
        releasing = [t for t, name in tl.gripper if name == 'releasing']
        tl.first_release_command_s = releasing[0] if releasing else None
    return tl


def handover_verdict(tl: Timeline, max_latency_s: float = 0.5) -> tuple[bool, str]:
    """Did the flight hand over exactly once, after a true pull began, within ``max_latency_s``?"""
    if not tl.pull_events:
        return (not tl.releases_s, 'no pull in this flight; ' +
                ('no release (correct)' if not tl.releases_s else f'released at {tl.releases_s[0]:.3f} s without a pull'))
    if len(tl.releases_s) != 1:
        return False, f'expected exactly one release, got {len(tl.releases_s)}'
    onset = tl.pull_events[0].start_s
    release_t = tl.first_release_command_s if tl.first_release_command_s is not None else tl.releases_s[0]
    latency = release_t - onset
    if latency < 0:
        return False, f'released {-latency:.3f} s before the pull began'
    if latency > max_latency_s:
        return False, f'release commanded {latency * 1e3:.0f} ms after the pull onset (limit {max_latency_s * 1e3:.0f} ms)'
    return True, (f'release commanded {latency * 1e3:.0f} ms after the pull onset; servo read back open '
                  f'{(tl.releases_s[0] - onset) * 1e3:.0f} ms after it')


def format_timeline(tl: Timeline) -> str:
    """A readable, time-ordered account of the flight."""
    rows: list[tuple[float, str]] = []
    for seg in tl.true_events:
        lat = tl.detection_latency_s(seg)
        rows.append((seg.start_s, f'person/world: {seg.interaction.label} begins (until {seg.end_s:.2f} s)'))
        if lat is not None:
            rows.append((seg.start_s + lat, f'detector: {seg.interaction.label} confirmed, {lat * 1e3:.0f} ms after onset'))
        elif seg.interaction != Interaction.WIND:
            rows.append((seg.end_s, f'detector: {seg.interaction.label} was NOT confirmed'))
    true_hits = {round(seg.start_s + lat, 6) for seg in tl.true_events
                 if (lat := tl.detection_latency_s(seg)) is not None}
    repeats = 0
    for t, c in tl.confirmed:
        if round(t, 6) in true_hits:
            continue
        if any(seg.interaction == c and seg.start_s <= t <= seg.end_s + 1.0 for seg in tl.true_events):
            repeats += 1  # the same event confirmed again after a flicker: not news
            continue
        rows.append((t, f'detector: {c.label} confirmed (no such true event: false alarm)'))
    for t, name in tl.gripper:
        rows.append((t, f'gripper: {name}'))
    rows.sort(key=lambda r: r[0])
    text = '\n'.join(f'  t = {t:7.3f} s  {text}' for t, text in rows)
    if repeats:
        text += f'\n  ({repeats} re-confirmations inside true events of the same class not listed)'
    return text


def plot_flight(data: dict[str, TopicArrays], tl: Timeline, path: Path, title: str = '') -> Path:
    """Write a PNG of z error, yaw, motor commands and class probabilities with true/detected events."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    colors = {Interaction.PULL: 'tab:red', Interaction.TWIST: 'tab:purple', Interaction.PUSH: 'tab:orange',
              Interaction.WIND: 'tab:cyan', Interaction.NONE: 'tab:gray'}
    fig, axes = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    t0 = 0.0  # sim time (or the bag's own clock) as recorded
    if 'ground_truth/odom' in data and 'setpoint' in data:
        odom, sp = data['ground_truth/odom'], data['setpoint']
        z_sp = np.interp(odom.stamp_s, sp.stamp_s, sp['pose.position.z'])
        axes[0].plot(odom.stamp_s - t0, z_sp - odom['pose.pose.position.z'], label='true z error [m]')
    if 'features' in data and len(data['features']):
        feats = data['features']
        names = list(feats['names'][0])
        values = np.stack([np.asarray(v, dtype=float) for v in feats['values']])
        if 'z_error_m' in names:
            axes[0].plot(feats.stamp_s - t0, values[:, names.index('z_error_m')], label='feature z_error_m (x G)')
        if 'yaw_rad' in names:
            axes[1].plot(feats.stamp_s - t0, values[:, names.index('yaw_rad')], label='feature yaw error [rad]')
    if 'motor_commands' in data and len(data['motor_commands']):
        mc = data['motor_commands']
        u = np.asarray(mc['commands'], dtype=float)
        axes[2].plot(mc.stamp_s - t0, (u[:, 0] + u[:, 2]) / 2, label='mean CW command')
        axes[2].plot(mc.stamp_s - t0, (u[:, 1] + u[:, 3]) / 2, label='mean CCW command')
    if 'detection' in data and len(data['detection']):
        det = data['detection']
        probs = np.stack([np.asarray(p, dtype=float) for p in det['probabilities']])
        for k, name in enumerate(det['class_names'][0]):
            cls = Interaction.from_label(name)
            axes[3].plot(det.stamp_s - t0, probs[:, k], label=f'P({name})', color=colors[cls])
    for ax in axes:
        for seg in tl.true_events:
            ax.axvspan(seg.start_s - t0, seg.end_s - t0, color=colors[seg.interaction], alpha=0.12)
        for t, c in tl.confirmed:
            ax.axvline(t - t0, color=colors[c], ls='--', lw=1)
        for t in tl.releases_s:
            ax.axvline(t - t0, color='k', lw=2)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='upper right', fontsize=8)
    axes[0].set_ylabel('z error [m]')
    axes[1].set_ylabel('yaw error [rad]')
    axes[2].set_ylabel('motor cmd')
    axes[3].set_ylabel('probability')
    axes[3].set_xlabel('time [s] (shaded: true interaction; dashed: confirmed detection; black: gripper open)')
    fig.suptitle(title or 'hdi_detector flight')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
