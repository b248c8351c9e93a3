"""The rig protocols in orchestrator/protocols.py describe the real driver on each simulator.

Each capability is checked on its own (``runtime_checkable`` isinstance), so a protocol that
asks for a member ``SerialRig`` lacks, or a renamed driver method, fails here; and a real
small class that has every capability but one is refused by that one and by those built on it.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from drivers.calibration import PressureCalibration, RigCalibration
from drivers.recording import Recording
from drivers.rig import RigSettings, SerialRig
from drivers.waveform import Waveform
from orchestrator import protocols
from tests.testing.cosim import require_simavr

CAPABILITIES = (
    protocols.Tares,
    protocols.PlaysWaves,
    protocols.Parks,
    protocols.Identifies,
    protocols.ReportsStatus,
    protocols.Reconnects,
    protocols.Closes,
)
COMPOSED = (protocols.RunsTrials, protocols.Rig)


# The Python twin reads a 12-bit ADC, the compiled firmware (ATmega) a 10-bit one.
@pytest.mark.parametrize(
    ("url", "adc_bits"), [("sim://dragonskin?seed=3", 12), ("simavr://dragonskin?seed=1", 10)]
)
def test_the_serial_rig_on_each_simulator_has_every_capability(url: str, adc_bits: int) -> None:
    if url.startswith("simavr://"):
        require_simavr()
    calibration = RigCalibration(pressure=PressureCalibration(adc_bits=adc_bits))
    rig = SerialRig(url, calibration=calibration, settings=RigSettings())
    try:
        assert rig.identity is not None  # the handshake's IDENTIFY answered
        for capability in CAPABILITIES + COMPOSED:
            assert isinstance(rig, capability), capability.__name__
    finally:
        rig.close()


class PlansOnly:
    """A rig that can run a trial's plan and nothing else: it cannot park."""

    def tare(self, trial_index: int = 0) -> object:
        return trial_index

    def run(
        self,
        waveform: Waveform,
        *,
        trial_index: int,
        abort_check: Callable[[], None] | None = None,
    ) -> Recording:
        raise NotImplementedError


def test_an_object_lacking_one_capability_is_refused_by_it_and_by_what_is_built_on_it() -> None:
    rig = PlansOnly()
    assert isinstance(rig, protocols.Tares)
    assert isinstance(rig, protocols.PlaysWaves)
    assert not isinstance(rig, protocols.Parks)
    assert not isinstance(rig, protocols.RunsTrials)
    assert not isinstance(rig, protocols.Rig)
    for capability in CAPABILITIES[3:]:
        assert not isinstance(rig, capability), capability.__name__
