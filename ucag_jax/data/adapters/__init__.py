"""Adapters from public formats to :class:`~ucag_jax.data.schema.Episode`.

* :mod:`~ucag_jax.data.adapters.robomimic` — LIBERO / robomimic HDF5 demonstrations.
* :mod:`~ucag_jax.data.adapters.lerobot` — LeRobot v3 datasets (parquet + mp4).
* :mod:`~ucag_jax.data.adapters.egodex` — EgoDex-style egocentric hand HDF5 (+ mp4).

Each has ``iter_episodes(path, ...) -> EpisodeStream``: iterate it for
validated episodes; ``stream.skipped`` is the :class:`AdapterReport` of the
files / demos / episodes skipped (corrupt input never raises), the views
masked (a missing camera: ``view_valid`` False, zero images) and notes.
Camera calibration, which these formats do not carry, is a
:class:`Calibration` (``Calibration.load(path)`` reads the JSON form).
"""

from ucag_jax.data.adapters._common import (AdapterReport, Calibration, CameraCalibration,
                                            EpisodeStream, placeholder_calibration)

FORMATS = ("robomimic", "lerobot", "egodex")

__all__ = ["AdapterReport", "Calibration", "CameraCalibration", "EpisodeStream", "FORMATS",
           "placeholder_calibration"]
