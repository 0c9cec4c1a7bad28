"""Lab file formats (CONTRACTS.md section 6): vendor exports in, OpenSense orientations out.

- :mod:`.xsens`: Xsens MT Manager ASCII exports (``--from xsens``), one file or a take;
- :mod:`.apdm`: APDM (Opal) CSV exports, both layouts, one recording per sensor
  (``--from apdm``);
- :mod:`.columns`: any delimited export with a column map (``--from columns --map``);
- :mod:`.opensense`: OpenSim OpenSense quaternion ``.sto`` files (``posture --format
  opensense``), with the frame convention documented there;
- :mod:`.common`: the import result, the rule for incomplete rows, output path checks.

Qt-free, as all of :mod:`magcal`.
"""

from .apdm import read_apdm
from .columns import ColumnMap, parse_column_map, read_columns
from .common import ImportResult
from .importer import IMPORT_FORMATS
from .opensense import common_time_base, read_sto, sensor_columns, sto_text, write_sto
from .xsens import read_xsens

__all__ = ["IMPORT_FORMATS", "ColumnMap", "ImportResult", "common_time_base",
           "parse_column_map", "read_apdm", "read_columns", "read_sto", "read_xsens",
           "sensor_columns", "sto_text", "write_sto"]
