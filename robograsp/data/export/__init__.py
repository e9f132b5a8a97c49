"""Datasets out (and LeRobot in): RoboGrasp episodes <-> other projects' formats.

* `lerobot.py`   LeRobotDataset v3.0 (parquet + MP4 videos), opened by LeRobot itself
* `lerobot_import.py`  the way back: a local LeRobot v3.0 dataset -> episodes
* `robomimic.py` one robomimic HDF5 file
* `fields.py`    the field mapping every format reads (docs/datasets.md shows it)
* `source.py`    finding and checking the episodes; atomic output
* `video.py`     the PyAV H.264 / AV1 writer (also the rollout videos of `robograsp eval`)
"""

from robograsp.data.export.lerobot import ExportResult, LeRobotExportConfig, export_lerobot
from robograsp.data.export.robomimic import RobomimicExportConfig, export_robomimic

__all__ = ["ExportResult", "LeRobotExportConfig", "RobomimicExportConfig", "export_lerobot",
           "export_robomimic"]
