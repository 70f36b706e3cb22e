"""Firmware export: a controller as a C99 header plus a test program that checks it against Python.

- :mod:`sim_core.controllers.firmware_adapter`: what an exportable controller declares (its module's ``FIRMWARE``);
- :mod:`sim_core.firmware.templates`: the C sources;
- :mod:`sim_core.firmware.generator`: :func:`~sim_core.firmware.generator.export_firmware` and
  :func:`~sim_core.firmware.generator.run_firmware_check`.

This package file imports nothing, so that controller modules can import the templates without
pulling in the generator (which imports the registry, which imports them).
"""
