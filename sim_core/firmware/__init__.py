"""Firmware export: a controller as a C99 header plus a test program that checks it against Python."""
from __future__ import annotations

from sim_core.firmware.generator import (SUPPORTED_CONTROLLERS, FirmwareCheck, FirmwareExport, export_firmware,
                                         run_firmware_check)

__all__ = ["SUPPORTED_CONTROLLERS", "FirmwareCheck", "FirmwareExport", "export_firmware", "run_firmware_check"]
