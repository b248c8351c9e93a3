"""The rig: waveform, recording, wire protocol, serial transport, simulated firmware, twin.

Never imports ``orchestrator``. The simulator may use ``estimators.shape`` for its ground truth.
"""

from drivers.recording import GroundTruth, Recording, RecordingQuality
from drivers.waveform import Waveform, triangle

__all__ = ["GroundTruth", "Recording", "RecordingQuality", "Waveform", "triangle"]
