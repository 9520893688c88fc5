"""ROS message types lapkit writes and reads, as rosbags typestores.

The standard types (sensor_msgs, geometry_msgs, nav_msgs, std_msgs) come from rosbags' stores;
two are added because no rosbags store ships them:

* ``oxts_msgs/msg/Ncom`` -- the OxTS ROS 2 driver's raw packet message (``oxts_ros2_driver``:
  ``std_msgs/Header header`` + ``uint8[72] raw_packet``; the driver hands ``raw_packet.data()``
  with ``NCOM_PACKET_LENGTH`` = 72 to the NCOM decoder).
* ``can_msgs/msg/Frame`` -- ros-industrial ``ros_canopen``/``ros2_canopen`` CAN frame.
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

NCOM = "oxts_msgs/msg/Ncom"
CAN_FRAME = "can_msgs/msg/Frame"
IMU = "sensor_msgs/msg/Imu"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
STRING = "std_msgs/msg/String"

_EXTRA = {
    NCOM: "std_msgs/Header header\nuint8[72] raw_packet\n",
    CAN_FRAME: (
        "std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\n"
        "uint8 dlc\nuint8[8] data\n"
    ),
}


def _with_extra(store: Stores) -> Typestore:
    ts = get_typestore(store)
    types = {}
    for name, text in _EXTRA.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


@cache
def typestore_ros2() -> Typestore:
    """ROS 2 Humble types plus Ncom and can Frame."""
    return _with_extra(Stores.ROS2_HUMBLE)


@cache
def typestore_ros1() -> Typestore:
    """ROS 1 Noetic types plus Ncom and can Frame (``Header`` with ``seq``)."""
    return _with_extra(Stores.ROS1_NOETIC)


@cache
def msgdef_ros2(typename: str) -> str:
    """Full ROS 2 message definition text (dependencies after ``=====`` lines), for MCAP."""
    return typestore_ros2().generate_msgdef(typename, ros_version=2)[0]
