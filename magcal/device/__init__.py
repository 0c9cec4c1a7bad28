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
from .detect import Detection, detect
from .emulator import EmulatedUnit, SampleSource, default_transport, ptys_available
from .handshake import ConnectOptions, Exchange
from .protocols import (
                        PROTOCOL_INFO,
                        PROTOCOL_LABELS,
                        PROTOCOLS,
                        DecoderStats,
                        ProtocolInfo,
                        make_decoder,
                        make_encoder,
                        sensor_for_protocol,
)
from .writer import RecordingWriter, meta_path_for

__all__ = ["Acquisition", "AcquisitionStats", "ConnectOptions", "DecoderStats", "Detection",
           "DeviceEvent", "EmulatedUnit", "Exchange", "NominalClock", "PROTOCOLS",
           "PROTOCOL_INFO", "PROTOCOL_LABELS", "ProtocolInfo", "RecordingWriter", "SampleBuffer",
           "SampleSource", "Samples", "default_transport", "detect", "make_decoder",
           "make_encoder", "meta_path_for", "open_port", "ptys_available", "sensor_for_protocol"]
