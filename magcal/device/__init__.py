"""The sensor-unit connection: wire protocols, acquisition, streaming recording, emulator.

Qt-free; the GUI uses :class:`Acquisition` (or :meth:`Acquisition.simulated`) and never
touches serial ports itself.
"""

from .acquisition import (
                          Acquisition,
                          AcquisitionStats,
                          DeviceEvent,
                          NominalClock,
                          SampleBuffer,
                          Samples,
                          open_port,
)
from .emulator import EmulatedUnit, SampleSource, default_transport, ptys_available
from .protocols import PROTOCOLS, DecoderStats, make_decoder, make_encoder, sensor_for_protocol
from .writer import RecordingWriter, meta_path_for

__all__ = ["Acquisition", "AcquisitionStats", "DecoderStats", "DeviceEvent", "EmulatedUnit",
           "NominalClock", "PROTOCOLS", "RecordingWriter", "SampleBuffer", "SampleSource",
           "Samples", "default_transport", "make_decoder", "make_encoder", "meta_path_for",
           "open_port", "ptys_available", "sensor_for_protocol"]
