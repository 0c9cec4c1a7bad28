"""magcal: in-situ magnetometer calibration for body-worn IMUs.

The core library is headless (numpy/scipy, no Qt). The desktop application lives in
``app/magcal_studio`` and only *shows* what this package computes.
"""

__version__ = "0.2.0"
