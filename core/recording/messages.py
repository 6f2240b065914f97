"""The ROS 2 messages a recording holds: schema names and their full ``ros2msg`` definitions.

A recording opens in Foxglove, ``ros2 bag play`` and ``rosbags`` because it keeps to the
ROS 2 profile: schema names ``pkg/msg/Type`` with ``ros2msg`` definitions (dependencies
included) and ``cdr`` on every channel.
"""

from __future__ import annotations

METADATA_NAME = "mentalist"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
NS = 1_000_000_000  # nanoseconds a second: MCAP log times and ROS stamps count them

_SEP = "=" * 80 + "\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """A ROS 2 style definition: the type's own text, then each dependency after a separator."""
    parts = [main]
    parts.extend(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)
    return "\n".join(parts)


_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_POSE_WITH_COV = "Pose pose\nfloat64[36] covariance\n"
_TWIST = "Vector3 linear\nVector3 angular\n"
_TWIST_WITH_COV = "Twist twist\nfloat64[36] covariance\n"
_TRANSFORM = "Vector3 translation\nQuaternion rotation\n"
_TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
_POSE_STAMPED = "std_msgs/Header header\nPose pose\n"
_ODOMETRY = (
    "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
)
_MAP_META_DATA = (
    "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\n"
    "geometry_msgs/Pose origin\n"
)
_OCCUPANCY_GRID = "std_msgs/Header header\nMapMetaData info\nint8[] data\n"
_PATH = "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n"
_LASER_SCAN = (
    "std_msgs/Header header\n"
    "float32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n"
    "float32 time_increment\nfloat32 scan_time\n"
    "float32 range_min\nfloat32 range_max\n"
    "float32[] ranges\nfloat32[] intensities\n"
)
_TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"
_STRING = "string data\n"

_D_HEADER = ("std_msgs/Header", _HEADER)
_D_TIME = ("builtin_interfaces/Time", _TIME)
_D_POINT = ("geometry_msgs/Point", _POINT)
_D_QUATERNION = ("geometry_msgs/Quaternion", _QUATERNION)
_D_POSE = ("geometry_msgs/Pose", _POSE)
_D_VECTOR3 = ("geometry_msgs/Vector3", _VECTOR3)

ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TWIST = "geometry_msgs/msg/Twist"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
PATH = "nav_msgs/msg/Path"
STRING = "std_msgs/msg/String"

MSGDEFS: dict[str, str] = {
    ODOMETRY: _msgdef(
        _ODOMETRY,
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/PoseWithCovariance", _POSE_WITH_COV),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
        ("geometry_msgs/TwistWithCovariance", _TWIST_WITH_COV),
        ("geometry_msgs/Twist", _TWIST),
        _D_VECTOR3,
    ),
    TF_MESSAGE: _msgdef(
        _TF_MESSAGE,
        ("geometry_msgs/TransformStamped", _TRANSFORM_STAMPED),
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/Transform", _TRANSFORM),
        _D_VECTOR3,
        _D_QUATERNION,
    ),
    TWIST: _msgdef(_TWIST, _D_VECTOR3),
    LASER_SCAN: _msgdef(_LASER_SCAN, _D_HEADER, _D_TIME),
    OCCUPANCY_GRID: _msgdef(
        _OCCUPANCY_GRID,
        _D_HEADER,
        _D_TIME,
        ("nav_msgs/MapMetaData", _MAP_META_DATA),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
    ),
    PATH: _msgdef(
        _PATH,
        _D_HEADER,
        _D_TIME,
        ("geometry_msgs/PoseStamped", _POSE_STAMPED),
        _D_POSE,
        _D_POINT,
        _D_QUATERNION,
    ),
    STRING: _msgdef(_STRING),
}
"""Full ``ros2msg`` definition text (dependencies included) for every type a Recorder writes."""


__all__ = [
    "LASER_SCAN",
    "MESSAGE_ENCODING",
    "METADATA_NAME",
    "MSGDEFS",
    "NS",
    "OCCUPANCY_GRID",
    "ODOMETRY",
    "PATH",
    "PROFILE",
    "SCHEMA_ENCODING",
    "STRING",
    "TF_MESSAGE",
    "TWIST",
]
