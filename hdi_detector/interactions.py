"""Interaction classes shared by the simulator labels, the datasets, the detector and the messages.

The integer values equal the constants of ``hdi_detector_msgs/Detection`` and
``hdi_detector_msgs/InteractionLabel``.
"""
from __future__ import annotations

from enum import IntEnum


class LabelledIntEnum(IntEnum):
    """An enum mirroring a message's integer constants, named in text by its lower-case ``label``."""

    @property
    def label(self) -> str:
        """Lower-case name used in messages (``*_name`` fields), CSV columns (``label_<name>``) and artifacts."""
        return self.name.lower()


class Interaction(LabelledIntEnum):
    """What acts on the drone: nobody, a person's pull/twist/push, or wind."""

    NONE = 0
    PULL = 1
    TWIST = 2
    PUSH = 3
    WIND = 4

    @classmethod
    def from_label(cls, name: str) -> 'Interaction':
        """Parse a lower- or upper-case class name; raises ValueError naming the valid ones."""
        try:
            return cls[name.strip().upper()]
        except KeyError:
            valid = ', '.join(i.label for i in cls)
            raise ValueError(f'unknown interaction class {name!r}; expected one of: {valid}') from None


CLASS_NAMES: tuple[str, ...] = tuple(i.label for i in Interaction)
