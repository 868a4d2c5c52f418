"""Release rule: what a confirmation must also show before it counts (issue 14 item 4).

The LSTM's n-consecutive confirmation alone dropped the cup in wind and confirmed classes while the
network warmed up from its zero state. :class:`ConfirmationGate` sits after :class:`ConfirmationFilter`
in :class:`~hdi_detector.detection.streaming.StreamingDetector` and withholds a confirmation

- for a run of one class that began within ``warmup_s`` of the first step or of a reset (gap, clock jump,
  ``reset()``), however long it lasts: the recurrent state had not seen enough of the stream (any class);
- for a pull, until the physics agrees: a person pulling down is a sustained downward external force.
  ``pull_gate`` needs the estimated external downward specific force ``pull_accel_mps2``
  (``hdi_detector.features.trim``) to stay at or above ``min_pull_mps2`` over the last ``sustain_s``;
  ``z_gate`` (for models without that feature) needs the height error ``z_error_m`` at or above
  ``min_z_error_m`` over the last ``sustain_s``;
- for a pull in gusty wind, until the force stands out of the wind (``pull_gate``, ``wind_k`` > 0): gusts
  push the vehicle up and down with a random force whose size is a property of the wind (MIL-HDBK-1797
  turbulence: sigma_w = 0.1 W20, about 0.3 to 0.6 m/s^2 on the carrying vehicle at 1.5 to 2x the Dryden
  sigmas and 2 to 3.5 m/s), and at those levels 2 to 3 sigma excursions reach a gentle pull's 0.7 to
  1.5 m/s^2 for a few hundred ms. The gate keeps a wind state, the RMS of ``pull_accel_mps2`` over the
  past (an exponential mean of its square that rises with time constant ``wind_attack_s`` and falls with
  ``wind_tau_s``, so a gust picking up raises the bar within seconds and a lull lowers it slowly; fed
  with a ``wind_lag_s`` delay so the pull being judged does not raise its own bar), and asks the
  sustained force to reach ``max(min_pull_mps2, wind_k * rms)``. Until the state has seen ``wind_min_s``
  of the stream no pull is let out: the wind is not known yet (start-up). The bar is also ``wind_peak_k``
  times the largest force of the lagged last ``wind_peak_s``: the RMS of a few seconds underestimates a
  wind that has just picked up, and one strong gust predicts the next better. Steps near a twist or a push
  (from ``wind_lag_s`` before a step the network calls one to ``wind_event_s`` after it) stay out of the
  state: a person's touch is not wind, and a tap before the pull would otherwise raise its bar. In calm air (RMS about 0.1 m/s^2) that is ``min_pull_mps2``; in
  strong gusts a pull has to be proportionally firmer, so a gentle pull in a 2x gust may be withheld:
  the trade the product makes is never to drop the cup.

A pull the network confirmed is confirmed by the gate at the first step of the same run where the
physics holds (``newly_confirmed`` is set there, once); a run that ends first is never confirmed.
Withholding only removes confirmations, so the rule can make the detector miss or delay a pull, never
add a release. The gate is pure logic on the step's values: the detector node and offline replay run
the same object.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from hdi_detector.features.definitions import PULL_ACCEL, Z_ERROR
from hdi_detector.interactions import Interaction

RULES = ('none', 'warmup', 'pull_gate', 'z_gate')
"""Names accepted by :func:`make_gate` (``auto`` picks ``pull_gate`` when the model has the force
feature, else ``warmup``)."""


@dataclass(frozen=True)
class GateParams:
    """Thresholds of the release rule, chosen on the tuning sets only (``test/bench/tune_release_rule.py``
    over ``sets/windy_tuning.json``, ``sets/windy_hard_tuning.json`` and the shipped DDS scenarios flown
    offline with seeds 0 to 5: 164 flights; the network ``default-sim-v4``; doc/detection.md): a pull needs
    0.4 m/s^2 held 0.15 s in calm air, and in gusts 4 times the wind state's RMS (rising in 2 s, falling in
    10 s, 1 s behind, known after 2 s of flight) and twice the largest force of the 5 s before that.
    Without the wind state 0.4 to 0.7 m/s^2 dropped 27 cups of the 80 strong-gust flights; RMS k 3.5
    alone dropped 3 of 164, k 4 none; the peak term (2x) removed k 3.5's 3, so both are kept as margin."""

    warmup_s: float = 0.5
    sustain_s: float = 0.15
    min_pull_mps2: float = 0.4
    min_z_error_m: float = 0.02
    wind_k: float = 4.0
    wind_tau_s: float = 10.0
    wind_attack_s: float = 2.0
    wind_lag_s: float = 1.0
    wind_min_s: float = 2.0
    wind_event_s: float = 0.3
    wind_peak_k: float = 2.0
    wind_peak_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ('warmup_s', 'sustain_s', 'min_pull_mps2', 'min_z_error_m', 'wind_k', 'wind_tau_s',
                     'wind_attack_s', 'wind_lag_s', 'wind_min_s', 'wind_event_s',
                     'wind_peak_k', 'wind_peak_s'):
            v = getattr(self, name)
            if not (v == v and v >= 0.0):
                raise ValueError(f'{name} must be >= 0, got {v}')


class ConfirmationGate:
    """Withholds confirmations (see the module docstring). One per stream; not thread-safe."""

    def __init__(self, rule: str, feature_names: Sequence[str], rate_hz: float,
                 params: GateParams | None = None) -> None:
        """``rule`` one of RULES; ``feature_names`` the model's (the physics channel is read from them)."""
        if rule not in RULES or rule == 'none':
            raise ValueError(f'release rule must be one of {", ".join(RULES[1:])}, got {rule!r}')
        self.rule = rule
        self.params = params if params is not None else GateParams()
        names = tuple(feature_names)
        self._channel: int | None = None
        self._threshold = 0.0
        if rule in ('pull_gate', 'z_gate'):
            feature = PULL_ACCEL if rule == 'pull_gate' else Z_ERROR
            if feature not in names:
                raise ValueError(f'release rule {rule!r} needs the feature {feature!r}; the model has {list(names)}')
            self._channel = names.index(feature)
            self._threshold = self.params.min_pull_mps2 if rule == 'pull_gate' else self.params.min_z_error_m
        self._window = max(1, int(round(self.params.sustain_s * float(rate_hz))))
        self._recent: deque[float] = deque(maxlen=self._window)
        self._wind = self._channel is not None and rule == 'pull_gate' and self.params.wind_k > 0.0
        self._lag_steps = max(1, int(round(self.params.wind_lag_s * float(rate_hz))))
        self._tau_steps = max(1.0, self.params.wind_tau_s * float(rate_hz))
        self._attack_steps = max(1.0, self.params.wind_attack_s * float(rate_hz))
        self._min_steps = int(round(self.params.wind_min_s * float(rate_hz)))
        self._event_steps = int(round(self.params.wind_event_s * float(rate_hz)))
        self._touch = (int(Interaction.TWIST), int(Interaction.PUSH))
        self._peak_steps = max(1, int(round(self.params.wind_peak_s * float(rate_hz))))
        self._peaks: deque[tuple[int, float]] = deque()  # (sample index, |x|), decreasing |x|: a sliding max
        # The wind state outlives reset(): a gap or a restart of the detector does not change the wind, and
        # forgetting it would lower the bar for the seconds it takes to learn it again.
        self._lagged: deque[float] = deque()
        self._lagged_sum = 0.0   # sum of the squares waiting in _lagged
        self._ms = 0.0           # the wind state: mean square of the channel, lagged
        self._ms_n = 0           # samples in it (a plain running mean until tau's worth)
        self._k = 0              # steps fed to the state
        self._last_touch = -10**9  # the last step the network called a twist or a push
        self.withheld: dict[str, int] = {'warmup': 0, 'physics': 0}
        self.reset()

    def reset(self) -> None:
        """A new stream or a reset of the detector: warm-up starts again, the physics history is empty (the
        wind state is kept)."""
        self._start_s: float | None = None
        self._recent.clear()
        self._run_class: int | None = None
        self._run_start_s = 0.0
        self._run_confirmed = False

    def wind_rms(self) -> float:
        """The wind state: RMS of ``pull_accel_mps2`` before the last ``wind_lag_s`` (0 without one);
        from the start of a stream until ``wind_lag_s`` has passed, the RMS of what there is."""
        if self._ms_n > 0:
            return math.sqrt(self._ms)
        return math.sqrt(self._lagged_sum / len(self._lagged)) if self._lagged else 0.0

    def pull_bar(self) -> float:
        """What the sustained force must reach now for a pull to be let out [m/s^2]."""
        if not self._wind:
            return self._threshold
        peak = self._peaks[0][1] if self._peaks else 0.0
        return max(self._threshold, self.params.wind_k * self.wind_rms(), self.params.wind_peak_k * peak)

    def _track_wind(self, x: float, interaction: int) -> None:
        sq = x * x
        k = self._k
        self._k = k + 1
        if interaction in self._touch:
            self._last_touch = k
        self._lagged.append(sq)
        self._lagged_sum += sq
        if len(self._lagged) > self._lag_steps:
            old = self._lagged.popleft()
            self._lagged_sum -= old
            if self._last_touch >= k - self._lag_steps - self._event_steps:
                return  # a touch from this sample's time - wind_event_s until now: not wind
            if self.params.wind_peak_k > 0.0:
                i, ax = k - self._lag_steps, math.sqrt(old)
                while self._peaks and self._peaks[-1][1] <= ax:
                    self._peaks.pop()
                self._peaks.append((i, ax))
                while self._peaks[0][0] <= i - self._peak_steps:
                    self._peaks.popleft()
            self._ms_n += 1
            tau = self._attack_steps if old > self._ms else self._tau_steps
            self._ms += (old - self._ms) / min(float(self._ms_n), tau)

    def update(self, stamp_s: float, values: Sequence[float], interaction: int, confirmed: bool) -> tuple[bool, bool]:
        """One step after the confirmation filter: (confirmed, newly_confirmed) as the gate lets them out."""
        if self._start_s is None:
            self._start_s = stamp_s
        if self._channel is not None:
            x = float(values[self._channel])
            self._recent.append(x)
            if self._wind:
                self._track_wind(x, interaction)
        if interaction != self._run_class:  # a new run of one class (the filter's run, followed step by step)
            self._run_class = interaction
            self._run_start_s = stamp_s
            self._run_confirmed = False
        if not confirmed:
            return False, False
        if self._run_start_s - self._start_s < self.params.warmup_s:
            # The run began while the network warmed up from its zero state: not confirmed, however long
            # it lasts (a later run of the same class is judged afresh).
            self.withheld['warmup'] += 1
            return False, False
        if interaction == int(Interaction.PULL) and self._channel is not None and not self._run_confirmed:
            ok = (len(self._recent) == self._window and min(self._recent) >= self.pull_bar()
                  and (not self._wind or self._ms_n >= self._min_steps))
            if not ok:
                self.withheld['physics'] += 1
                return False, False
        newly = not self._run_confirmed
        self._run_confirmed = True
        return True, newly


def make_gate(rule: str, feature_names: Sequence[str], rate_hz: float,
              params: GateParams | None = None) -> ConfirmationGate | None:
    """The gate for ``rule`` ('none' -> None; 'auto' -> pull_gate with the force feature, else warmup)."""
    if rule == 'auto':
        rule = 'pull_gate' if PULL_ACCEL in tuple(feature_names) else 'warmup'
    if rule == 'none':
        return None
    return ConfirmationGate(rule, feature_names, rate_hz, params)
