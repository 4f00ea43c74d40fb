"""The machine a report ran on, so its timings can be read (and compared) later.

`bake.machine` describes the hardware and the numeric libraries; the report adds the
version of ``flip-evaluator``, whose FLIP numbers are in every row.
"""

from __future__ import annotations

from importlib.metadata import version

from bake import machine


def machine_info() -> dict:
    try:
        flip_version = version("flip-evaluator")
    except Exception:  # noqa: BLE001 - only informative
        flip_version = None
    return {**machine.machine_info(), "flip_evaluator": flip_version}
