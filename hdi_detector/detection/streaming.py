"""Streaming LSTM inference: one feature step in, one classification out, (h, c) carried between steps.

Recomputing the LSTM over a window at every step costs O(window) per step; carrying the recurrent state
costs O(1) and gives the same numbers as running the model over the whole sequence at once (tested).

The detector runs on a numpy artifact (``hdi_detector.artifact.load_numpy_artifact``, the vehicle's ``.npz``)
without torch; torch is imported only for the torch step (``backend='torch'``) or a torch artifact.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from typing import Any

import numpy as np

from hdi_detector.artifact.meta import ArtifactInfo
from hdi_detector.artifact.npz import NumpyArtifact
from hdi_detector.detection import lstm_step
from hdi_detector.detection.confirmation import ConfirmationFilter
from hdi_detector.detection.release_rule import GateParams, make_gate
from hdi_detector.interactions import Interaction

# A reset or rejection reason is a short machine-readable key; the long text goes in reset_reason.
REJECT_NON_FINITE = 'non_finite'
REJECT_NAMES = 'names_mismatch'
REJECT_LENGTH = 'wrong_length'
REJECT_STAMP = 'stamp_not_increasing'
REJECT_OUT_OF_RANGE = 'out_of_range'     # a value beyond max_abs_z training standard deviations of its mean
REJECT_STATE = 'non_finite_state'        # the step made the LSTM output NaN/Inf: state reset, step dropped
RESET_NON_FINITE = 'non_finite_state'
MAX_ABS_Z = 1000.0
"""Feature values further than this many training standard deviations from the training mean are not data
(issue 20: one value at 1e300 turned the LSTM state to NaN for good)."""
RESET_GAP = 'gap'
RESET_BACKWARDS = 'time_backwards'
RESET_MANUAL = 'manual'


DEFAULT_CONFIRMATION_S = 0.1
"""Default confirmation time when the artifact records no n: 25 steps at 250 Hz. A person's twist or pull
lasts 0.8 s to 1.6 s (real flights), so 0.1 s delays a confirmation little while filtering the lone,
few-step positives the paper's threshold is for."""


class DetectorConfigError(ValueError):
    """The artifact, the confirmation settings or the stream's feature names do not fit together."""


NUMPY_STEP_DTYPE = np.float64
"""Precision of the numpy step. In float64 it is the exact LSTM (torch's forward run in float64, to ~1e-15), so
the vehicle's probabilities differ from torch's float32 step (``backend='torch'``) only by torch's own rounding:
below 8.4e-7 on the four sample bags. In float32 numpy added a second rounding, independent of torch's (a
different summation order in its matrix-vector products): up to 1.2e-6 between the two (issue 21). The cost is
a few microseconds per step."""


def default_confirmation_steps(artifact: ArtifactInfo) -> int:
    """The n to use when none is given: the artifact's ``confirmation_steps`` (the n its evaluation used)
    when training recorded one (> 1), else DEFAULT_CONFIRMATION_S worth of steps at its feature rate."""
    recorded = int(getattr(artifact.meta, 'confirmation_steps', 1))
    if recorded > 1:
        return recorded
    return max(1, round(DEFAULT_CONFIRMATION_S * float(artifact.feature_rate_hz)))


@dataclass(frozen=True)
class DetectionResult:
    """Classification of one feature step.

    ``probabilities`` are the softmax outputs in the order of ``class_names`` (the artifact's order);
    ``interaction`` is the most likely class; ``consecutive_steps``, ``confirmed`` and
    ``newly_confirmed`` come from :class:`ConfirmationFilter`; ``reset_reason`` is set (text) when the
    recurrent state was reset just before this step (gap, time going backwards, ``reset()``); the very
    first step starts from the zero state without a reason.
    """

    stamp_s: float
    interaction: Interaction
    probabilities: np.ndarray
    class_names: tuple[str, ...]
    consecutive_steps: int
    confirmed: bool
    newly_confirmed: bool
    reset_reason: str | None = None

    @property
    def interaction_name(self) -> str:
        """Lower-case class name ("none", "pull", ...)."""
        return self.interaction.label


def class_interactions(class_names: Sequence[str]) -> tuple[Interaction, ...]:
    """Map an artifact's class names to :class:`Interaction` values (clear error on an unknown name)."""
    try:
        return tuple(Interaction.from_label(name) for name in class_names)
    except ValueError as exc:
        raise DetectorConfigError(f'artifact class names {list(class_names)}: {exc}') from None


def names_mismatch(expected: Sequence[str], got: Sequence[str]) -> str | None:
    """None when ``got`` equals ``expected`` (same names, same order); else a message saying how they differ."""
    expected, got = tuple(expected), tuple(got)
    if expected == got:
        return None
    missing = [n for n in expected if n not in got]
    extra = [n for n in got if n not in expected]
    if not missing and not extra:
        return f'feature order differs: artifact expects {list(expected)}, stream has {list(got)}'
    return (f'feature names differ: artifact expects {list(expected)}, stream has {list(got)}'
            f' (missing {missing}, unexpected {extra})')


def _softmax(logits: np.ndarray) -> np.ndarray:
    """Softmax in float64 (sums to 1 to float32 precision after the cast), returned as float32."""
    z = logits.astype(np.float64)
    e = np.exp(z - z.max())
    return (e / e.sum()).astype(np.float32)


def _last_logits(logits: Any) -> Any:
    """Logits of the last time step, (batch, classes), whether the model returns (B, T, C) or (B, C)."""
    return logits[:, -1, :] if logits.dim() == 3 else logits


class _ArtifactInference:
    """What the streaming and windowed detectors share: validation, normalisation, model, classes.

    ``artifact`` is a :class:`NumpyArtifact` (arrays; torch-free) or a torch ``artifact.pt.Artifact``.
    """

    def __init__(self, artifact: ArtifactInfo, feature_names: Sequence[str] | None) -> None:
        # The loaders have validated the metadata (lengths, std > 0, known classes, rate > 0).
        self.artifact = artifact
        self.feature_names: tuple[str, ...] = tuple(artifact.feature_names)
        self.class_names: tuple[str, ...] = tuple(artifact.class_names)
        self.classes = class_interactions(self.class_names)
        self.feature_rate_hz = float(artifact.feature_rate_hz)
        self.model_id = str(artifact.model_id)
        self.model: Any = getattr(artifact, 'model', None)  # the torch network, built only when needed
        self._mean = np.asarray(artifact.norm_mean, dtype=np.float64)
        self._std = np.asarray(artifact.norm_std, dtype=np.float64)
        if feature_names is not None:
            problem = names_mismatch(self.feature_names, feature_names)
            if problem is not None:
                raise DetectorConfigError(f'model artifact {self.model_id!r}: {problem}')

    def _use_torch(self, num_threads: int | None) -> None:
        """Import torch and build the network (from the arrays of a numpy artifact) for the torch step."""
        try:
            import torch
        except ImportError:
            raise DetectorConfigError('the torch step needs torch, which is not installed (the numpy step does '
                                      'not)') from None
        self._torch = torch
        if num_threads is not None:
            # One core per detector: the vehicle's CPU runs the estimator, features and control too, and
            # intra-op threads only add synchronisation overhead for batch-1 steps.
            torch.set_num_threads(int(num_threads))
        if self.model is None:
            from hdi_detector.artifact.pt import torch_artifact
            self.model = torch_artifact(self.artifact).model
        self.model.eval()

    def _normalise(self, values: np.ndarray) -> np.ndarray:
        """Z-score with the training statistics, the same arithmetic as ``Artifact.normalise``, as float32."""
        return ((values - self._mean) / self._std).astype(np.float32)

    def _probabilities(self, logits: Any) -> np.ndarray:
        return _softmax(_last_logits(logits)[0].numpy())


class StreamingDetector(_ArtifactInference):
    """Per-step LSTM classification with the paper's n-consecutive confirmation.

    ``artifact`` is a loaded model artifact (``hdi_detector.artifact.load_numpy_artifact``, or a torch one
    from ``hdi_detector.artifact.pt.load_artifact``): feature_names, feature_rate_hz, norm_mean,
    norm_std, class_names, model_id, and the weights. ``confirmation_steps`` is
    the paper's n; a gap between accepted steps longer than ``max_gap_s`` resets the recurrent state and
    the count (the LSTM assumes evenly spaced steps). ``feature_names``, when given, is checked against the
    artifact here (DetectorConfigError on mismatch).
    """

    def __init__(
        self,
        artifact: ArtifactInfo,
        confirmation_steps: int,
        max_gap_s: float,
        feature_names: Sequence[str] | None = None,
        num_threads: int | None = 1,
        backend: str = 'auto',
        release_rule: str = 'none',
        gate_params: GateParams | None = None,
    ) -> None:
        """Validate everything up front; raises DetectorConfigError with a message naming the problem.

        ``backend``: 'numpy' runs the step as numpy matrix-vector products (``lstm_step``, ~5x cheaper per
        step than torch's batch-1 call overhead), 'torch' calls the model under ``torch.inference_mode``,
        'auto' picks numpy when it reproduces the model exactly (HdiLstm or an ensemble of them; always for a
        numpy artifact), else torch. Only the torch step imports torch (``num_threads``: its intra-op threads).
        ``release_rule``: 'none', or a ``release_rule.RULES`` name / 'auto' (the detector node's default):
        a :class:`~hdi_detector.detection.release_rule.ConfirmationGate` withholds confirmations during the
        warm-up after a (re)start and pulls the physics does not back.
        """
        super().__init__(artifact, feature_names)
        try:
            self.gate = make_gate(release_rule, self.feature_names, self.feature_rate_hz, gate_params)
        except ValueError as exc:
            raise DetectorConfigError(f'model artifact {self.model_id!r}: {exc}') from None
        self.release_rule = 'none' if self.gate is None else self.gate.rule
        self.configure(confirmation_steps, max_gap_s)
        if backend not in ('auto', 'numpy', 'torch'):
            raise DetectorConfigError(f"backend must be 'auto', 'numpy' or 'torch', got {backend!r}")
        self._np_step = None
        if backend != 'torch':
            if isinstance(artifact, NumpyArtifact):
                self._np_step = lstm_step.numpy_step(artifact.weights, artifact.architecture, NUMPY_STEP_DTYPE)
            else:  # a torch artifact: its state dict as arrays, where the numpy step reproduces the network
                from hdi_detector.artifact.pt import numpy_weights
                try:
                    self._np_step = lstm_step.numpy_step(numpy_weights(self.model), self.model.architecture(),
                                                         NUMPY_STEP_DTYPE)
                except ValueError as exc:
                    if backend == 'numpy':
                        raise DetectorConfigError(f'numpy backend cannot run this model: {exc}') from None
        self.backend = 'numpy' if self._np_step is not None else 'torch'
        self._in_dtype = NUMPY_STEP_DTYPE if self._np_step is not None else np.float32   # torch's: the weights'
        if self.backend == 'torch':
            self._use_torch(num_threads)
        self._state: Any = None  # carried (h, c) (numpy or torch, per the backend)
        self._last_stamp_s: float | None = None
        self._pending_reset: str | None = None  # the first step starts from the zero state, no reset
        self.steps = 0
        self.missing_steps = 0
        """Feature steps absent between accepted ones (holes shorter than max_gap_s); each restarts the count."""
        self.max_abs_z = MAX_ABS_Z
        self.rejections: Counter[str] = Counter()
        self.resets: Counter[str] = Counter()

    def configure(self, confirmation_steps: int | None = None, max_gap_s: float | None = None) -> None:
        """Set n and/or max_gap_s (validated; DetectorConfigError/ValueError). A new n restarts the count."""
        if confirmation_steps is not None:
            self.confirmation = ConfirmationFilter(confirmation_steps)
            self.confirmation_steps = self.confirmation.n
        if max_gap_s is not None:
            step_s = 1.0 / self.feature_rate_hz
            if not (math.isfinite(float(max_gap_s)) and float(max_gap_s) > step_s):
                raise DetectorConfigError(
                    f'max_gap_s must exceed one feature step ({step_s:.4f} s at {self.feature_rate_hz:g} Hz), '
                    f'got {max_gap_s!r}')
            self.max_gap_s = float(max_gap_s)

    @property
    def last_stamp_s(self) -> float | None:
        """Stamp of the last accepted step (None before the first or after reset())."""
        return self._last_stamp_s

    def check_stream(self, names: Sequence[str], feature_set: str | None = None,
                     rate_hz: float | None = None) -> str | None:
        """None when a stream with these names (and set/rate, when given) fits the artifact; else why not."""
        problem = names_mismatch(self.feature_names, names)
        if problem is not None:
            return problem
        expected_set = self.artifact.feature_set
        if feature_set and feature_set != expected_set:
            return f'feature set {feature_set!r} differs from the artifact\'s {expected_set!r}'
        if rate_hz is not None and rate_hz > 0 and not math.isclose(rate_hz, self.feature_rate_hz, rel_tol=1e-6):
            return f'feature rate {rate_hz:g} Hz differs from the artifact\'s {self.feature_rate_hz:g} Hz'
        return None

    def reset(self, reason: str = 'reset requested') -> None:
        """Zero the LSTM state and the confirmation count; the next result carries ``reason``."""
        self._state = None
        self._last_stamp_s = None
        self.confirmation.reset()
        if self.gate is not None:
            self.gate.reset()
        self._pending_reset = reason
        self.resets[RESET_MANUAL] += 1

    def step(self, stamp_s: float, names: Sequence[str], values: Sequence[float] | np.ndarray) -> DetectionResult | None:
        """Classify one feature step of raw (not z-scored) ``values`` named ``names``.

        Returns None, counts the reason in ``rejections`` and leaves the state untouched when the step is
        rejected: names/order not the artifact's, wrong length, a NaN/Inf value, a value beyond ``max_abs_z``
        training standard deviations, or a stamp not after the last accepted one (a stamp going back by
        max_gap_s or more means a restart and resets instead). A step whose output is not finite resets the
        state (counted in ``resets`` and ``rejections`` as 'non_finite_state') and returns None.
        """
        if tuple(names) != self.feature_names:  # < 1 us for 7 names: checked on every step
            self.rejections[REJECT_NAMES] += 1
            return None
        x = np.asarray(values, dtype=np.float64)
        if x.shape != (len(self.feature_names),):
            self.rejections[REJECT_LENGTH] += 1
            return None
        stamp_s = float(stamp_s)
        if not (np.isfinite(x).all() and math.isfinite(stamp_s)):
            self.rejections[REJECT_NON_FINITE] += 1
            return None
        z64 = (x - self._mean) / self._std   # _normalise's arithmetic, bounded before the float32 cast
        if float(np.abs(z64).max()) > self.max_abs_z:
            self.rejections[REJECT_OUT_OF_RANGE] += 1
            return None
        z = z64.astype(self._in_dtype)
        reason = self._gap_reset(stamp_s)
        if reason is False:
            self.rejections[REJECT_STAMP] += 1
            return None
        if self._np_step is not None:
            logits, self._state = self._np_step(z, self._state)
            probs = _softmax(logits)
        else:
            torch = self._torch
            xt = torch.from_numpy(z).view(1, 1, -1)
            with torch.inference_mode():
                logits, self._state = self.model(xt, self._state)
            probs = self._probabilities(logits)
        if not np.isfinite(probs).all():
            # Checked every step (NaN in h or c reaches the logits the same step): never carried on.
            self._state = None
            self.confirmation.reset()
            self._pending_reset = 'the LSTM output was not finite: state reset'
            self.resets[RESET_NON_FINITE] += 1
            self.rejections[REJECT_STATE] += 1
            return None
        k = int(probs.argmax())
        interaction = self.classes[k]
        conf = self.confirmation.update(interaction)
        confirmed, newly = conf.confirmed, conf.newly_confirmed
        if self.gate is not None:  # the release rule (release_rule.py) may withhold the confirmation
            confirmed, newly = self.gate.update(stamp_s, x, int(interaction), confirmed)
        self._last_stamp_s = stamp_s
        self.steps += 1
        return DetectionResult(stamp_s, interaction, probs, self.class_names, conf.consecutive_steps,
                               confirmed, newly, reason)

    def _gap_reset(self, stamp_s: float) -> str | None | bool:
        """Reset reason for this step (None: carry on), or False to reject a duplicate/slightly old stamp."""
        reason = self._pending_reset
        last = self._last_stamp_s
        if last is not None:
            dt_s = stamp_s - last
            if dt_s > self.max_gap_s:
                reason = f'gap of {dt_s:.3f} s since the last step exceeds max_gap_s {self.max_gap_s:g} s'
                self.resets[RESET_GAP] += 1
            elif dt_s <= -self.max_gap_s:
                reason = f'time went back by {-dt_s:.3f} s (restart or replay)'
                self.resets[RESET_BACKWARDS] += 1
            elif dt_s <= 0.0:
                return False
            elif dt_s > 1.5 / self.feature_rate_hz:
                # Steps missing in between (skipped upstream or lost): the LSTM carries on over the hole, but n
                # consecutive steps must be n consecutive steps, so the count restarts (issue 20 item 5).
                self.missing_steps += int(round(dt_s * self.feature_rate_hz)) - 1
                self.confirmation.reset()
        if reason is not None:
            self._state = None
            self.confirmation.reset()
            if self.gate is not None:
                self.gate.reset()
        self._pending_reset = None
        return reason
