"""Vehicle logs: writers (MCAP, ROS 1/2 bags, NCOM, CAN logs), readers, NCOM codec, DBCs.

Writing (for the simulator)::

    from lapkit.logs import RunData, write_log, write_all
    run = RunData.from_enu(track, x, y, z, t_s=t, vel_enu_mps=..., ...)
    write_log("run.mcap", run)          # or .bag, .ncom, .log/.asc/.blf, NAME_ros2/, NAME_ros2mcap/

Reading: :func:`lapkit.logs.readers.read_log` (format from suffix/content) and
:func:`lapkit.logs.info.log_info`.
"""

from lapkit.logs.errors import LogError
from lapkit.logs.writer import (
    OXTS_DRIVER_RATES_HZ,
    TOPICS,
    RunData,
    write_all,
    write_can_log,
    write_log,
    write_mcap,
    write_ncom,
    write_rosbag1,
    write_rosbag2,
)

__all__ = [
    "OXTS_DRIVER_RATES_HZ",
    "TOPICS",
    "LogError",
    "RunData",
    "write_all",
    "write_can_log",
    "write_log",
    "write_mcap",
    "write_ncom",
    "write_rosbag1",
    "write_rosbag2",
]
