"""detector_node: streaming LSTM touch detection, `features` in, `detection` out at every feature step.

Topics
    features  (hdi_detector_msgs/Features, subscribed, best effort: matches a reliable or best-effort
              feature publisher)
    detection (hdi_detector_msgs/Detection, published reliable depth 10 for every accepted step)
    /diagnostics (diagnostic_msgs/DiagnosticArray, 1 Hz: features in and detections out against the model's
              rate, staleness, rejections)
Parameters
    model_path (string, '' = the model shipped in the package: models/default.npz; a .pt path is read from the
    .npz beside it, without torch), confirmation_steps (int, the paper's n;
    0 = the artifact's n, else 0.1 s of steps at its rate), max_gap_s (float), backend (string,
    'auto' | 'numpy' | 'torch'; only 'torch' imports torch, and loads a .pt model_path itself), release_rule
    (string, 'auto' | 'none' | 'warmup' | 'pull_gate' | 'z_gate', hdi_detector.detection.release_rule),
    io_loop ('waitset' | 'executor', see hdi_detector.nodes.sensor_loop).
    The feature set and rate come from the artifact.

It refuses to run (non-zero exit, clear error) when the artifact is missing or corrupt, or when the first
Features message's names, set or rate do not match the artifact; later mismatching messages are counted
and rejected, as are NaN/Inf features, values beyond MAX_ABS_Z training standard deviations, steps stamped
beyond max_future_stamp_s / max_stamp_age_s of the node's own clock (sim time under use_sim_time) and steps
stamped before the last accepted one (unless the node clock went back too: then the state is reset). A step
whose LSTM output is not finite resets the state (counted). The counts are in the exit summary.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any

# The per-step matrix-vector products are tiny: BLAS threads would only add wake-up latency and steal the
# estimator's and feature node's cores. Must be set before numpy loads its BLAS.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from hdi_detector.detection.streaming import (DetectorConfigError, StreamingDetector,
                                              default_confirmation_steps)
from hdi_detector.artifact import ArtifactError, load_numpy_artifact
from hdi_detector.nodes.parameters import declare_parameters, param
from hdi_detector.nodes.sensor_loop import IoLoopParams, check_io_loop, drain, spin_node
from hdi_detector.health import RateCheck
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.qos import DETECTION_QOS
from hdi_detector.input_checks import BACKWARDS, CheckedInput
from hdi_detector.nodes.node_guard import (NodeClock, ParameterLockParams, StampGuardParams,
                                           lock_parameters, stamp_guard)
from hdi_detector.rosio.stamps import header_s
from hdi_detector_msgs.msg import Detection, Features

NODE_NAME = 'detector_node'
EXIT_BAD_ARTIFACT = 1
EXIT_STREAM_MISMATCH = 2
LOG_THROTTLE_S = 2.0


class StreamMismatchError(RuntimeError):
    """The feature stream does not fit the model artifact; raised out of spin to stop the node."""


@dataclass(frozen=True)
class DetectorNodeParams(IoLoopParams, StampGuardParams, ParameterLockParams):
    """detector_node's parameters (confirmation_steps and max_gap_s are settable at run time)."""

    model_path: str = param('', (
        "Model artifact to load: .npz (numpy weights, no torch needed), or a .pt whose .npz beside it is read (with "
        "backend 'torch': the .pt itself); '' = the model shipped in the package (hdi_detector/models/default.npz). "
        'The feature set, feature rate and classes come from it.'), read_only=True)
    confirmation_steps: int = param(0, (
        "The paper's n: feature steps in a row a non-NONE class must be the most likely to be confirmed. 0 = the "
        "artifact's recorded n, or 0.1 s of steps at its feature rate (25 at 250 Hz)."), (0, 100000))
    max_gap_s: float = param(0.1, (
        'A gap between feature steps longer than this [s] resets the LSTM state and the count (the model assumes '
        'evenly spaced steps); must exceed one feature step.'), (0.0, 60.0))
    backend: str = param('auto', (
        "Inference of one step: 'numpy' (matrix-vector products, the fast path), 'torch' (the model's forward under "
        "inference_mode; needs torch installed) or 'auto' (numpy when it reproduces the model exactly, which it does "
        'for every artifact training writes).'), read_only=True)
    release_rule: str = param('auto', (
        "What a confirmation must also show (hdi_detector.detection.release_rule): 'auto' (pull_gate when the model "
        "has the pull_accel_mps2 feature, else warmup), 'none' (the n-consecutive filter alone), 'warmup' (no "
        "confirmation in the first 0.5 s after a start or reset), 'pull_gate' (+ a pull needs a sustained estimated "
        "downward force), 'z_gate' (+ a pull needs a sustained height error)."), read_only=True)


class DetectorNode(Node):
    """Thin wrapper around :class:`StreamingDetector` (all logic lives there)."""

    parameter_types = (DetectorNodeParams,)

    def __init__(self, **kwargs: Any) -> None:
        """Load the artifact and build the detector; raises ArtifactError / DetectorConfigError."""
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, DetectorNodeParams)
        model_path, backend = p.model_path, p.backend
        if backend == 'torch' and str(model_path).endswith('.pt'):
            from hdi_detector.artifact.pt import load_artifact  # torch, asked for by the parameter
            artifact = load_artifact(model_path)
        else:
            artifact = load_numpy_artifact(model_path)
        n = p.confirmation_steps or default_confirmation_steps(artifact)
        self.detector = StreamingDetector(artifact, n, p.max_gap_s, backend=backend, release_rule=p.release_rule)
        self.get_logger().info(
            f'model {artifact.model_id!r} from {artifact.path}: features {list(artifact.feature_names)} '
            f'(set {artifact.feature_set!r}) at {artifact.feature_rate_hz:g} Hz, classes '
            f'{list(artifact.class_names)}; confirmation n={n} '
            f'({n / artifact.feature_rate_hz:.3f} s), max_gap_s={p.max_gap_s:g}, '
            f'{self.detector.backend} step, release rule {self.detector.release_rule}')

        # One message reused for every step: the constant fields are set once.
        self._out = Detection()
        self._out.class_names = list(self.detector.class_names)
        self._out.model_id = self.detector.model_id
        self._out.confirmation_steps = self.detector.confirmation_steps
        self._stream_checked = False
        self.published = 0

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(Detection, 'detection', DETECTION_QOS)
        self._sub = self.create_subscription(Features, 'features', self._on_features, qos_profile_sensor_data)
        self.io_loop = check_io_loop(p)
        rate_hz = float(self.detector.artifact.feature_rate_hz)
        self.diagnostics = Diagnostics(self, hardware_id=self.detector.model_id)
        self.diagnostics.add_rates('detection chain', [
            RateCheck('features', lambda: self.published + sum(self.detector.rejections.values()),
                      expected_hz=rate_hz, stale_s=0.5),
            RateCheck('detection', lambda: self.published, expected_hz=rate_hz, stale_s=0.5)],
            extra=lambda: {'model_id': self.detector.model_id, 'confirmation_steps': self.detector.confirmation_steps}
            | {f'rejected.{k}': v for k, v in self.detector.rejections.items()}
            | {'missing_steps': self.detector.missing_steps})
        # Stamps against this node's own clock, both ways (issue 20: one old-stamped message reset the LSTM).
        self._node_clock = NodeClock(self)
        self._features_check = CheckedInput('features', stamp_guard(p))
        self.parameters_locked = lock_parameters(self, p.parameters_locked)

    @property
    def input_rejections(self):
        """Features refused before the detector, by '<input>.<reason>' (stamps against the node clock)."""
        return self._features_check.rejections

    def drain(self) -> None:
        """Handle every Features message that has arrived (the wait-set loop's drain)."""
        self._node_clock.refresh()  # one clock reading per batch: the steps are judged against it
        drain(self._sub, 1000)

    def _stamp_ok(self, stamp_s: float) -> bool:
        """The step's stamp against the node clock and the last accepted step: a stamp behind the last one is
        refused (counted) unless the node clock itself went back (a restart: the detector is reset then)."""
        if self.io_loop != 'waitset':
            self._node_clock.refresh()
        if not self._node_clock.accept(self._features_check, stamp_s):
            return False
        now_s = self._node_clock.now_s
        last = self.detector.last_stamp_s
        if last is not None and stamp_s <= last:
            if now_s < last - self._features_check.guard.max_future_s:
                self.detector.reset(f'the node clock went back from {last:.3f} s to {now_s:.3f} s')
                return True
            return stamp_s == last or self._features_check.reject(BACKWARDS)  # a duplicate: the detector counts it
        return True

    @property
    def stream_subscriptions(self) -> tuple:
        """The features subscription (what the wait-set loop waits on)."""
        return (self._sub,)

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        """confirmation_steps and max_gap_s may change at run time (a new n restarts the count)."""
        for p in params:
            try:
                if p.name == 'confirmation_steps':
                    n = int(p.value) or default_confirmation_steps(self.detector.artifact)
                    self.detector.configure(confirmation_steps=n)
                    self._out.confirmation_steps = n
                elif p.name == 'max_gap_s':
                    self.detector.configure(max_gap_s=float(p.value))
            except (ValueError, DetectorConfigError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_features(self, msg: Features) -> None:
        if not self._stream_checked:
            problem = self.detector.check_stream(msg.names, msg.feature_set, msg.feature_rate_hz)
            if problem is not None:
                raise StreamMismatchError(
                    f'the features stream does not fit model {self.detector.model_id!r}: {problem}. '
                    'Run the feature node with the feature set the model was trained on, or load the model '
                    'trained for this feature set (parameter model_path).')
            self._stream_checked = True
        stamp_s = header_s(msg.header)
        result = self.detector.step(stamp_s, msg.names, msg.values) if self._stamp_ok(stamp_s) else None
        if result is None:
            self.get_logger().warning(
                f'rejected feature steps so far: {dict(self.detector.rejections + self.input_rejections)}',
                throttle_duration_sec=LOG_THROTTLE_S)
            return
        if result.reset_reason is not None:
            self.get_logger().info(f'LSTM state reset at t={stamp_s:.3f} s: {result.reset_reason}')
        if result.newly_confirmed:
            k = self.detector.class_names.index(result.interaction_name)
            self.get_logger().info(
                f'CONFIRMED {result.interaction_name} at t={stamp_s:.3f} s after {result.consecutive_steps} '
                f'steps (p={float(result.probabilities[k]):.3f})')
        out = self._out
        out.header = msg.header
        out.interaction = int(result.interaction)
        out.interaction_name = result.interaction_name
        out.probabilities = result.probabilities.tolist()
        out.consecutive_steps = result.consecutive_steps
        out.confirmed = result.confirmed
        self._pub.publish(out)
        self.published += 1


def main(args: list[str] | None = None) -> int:
    """Run the node; exit status 1 on a missing/corrupt artifact, 2 on a feature stream that does not fit."""
    def summary(node: DetectorNode) -> str:
        det = node.detector
        return (f'published {node.published} detections; rejections: {dict(det.rejections)}; '
                f'input rejections: {dict(node.input_rejections)}; resets: {dict(det.resets)}; '
                f'missing steps: {det.missing_steps}')

    return run_node(NODE_NAME, DetectorNode, args=args, spin=spin_node, summary=summary,
                    start_errors=(ArtifactError, DetectorConfigError, InvalidParameterValueException, ValueError),
                    start_exit=EXIT_BAD_ARTIFACT,
                    run_errors={StreamMismatchError: (EXIT_STREAM_MISMATCH, 'refusing to run')})


if __name__ == '__main__':
    sys.exit(main())
