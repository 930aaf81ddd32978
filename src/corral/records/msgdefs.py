"""The ROS 2 message definitions an MCAP log uses, as ``mcap_ros2`` wants them.

Each is the ``.msg`` text of a type followed by the definitions it uses, each
after a line of ``=`` and a ``MSG: pkg/Name`` line (the concatenated form
``ros2 bag record`` writes into an MCAP schema).  They are the ROS 2 Humble
definitions (``visualization_msgs/Marker`` without Iron's texture fields), so
a ROS 2 reader, Foxglove and :class:`mcap_ros2.decoder.DecoderFactory` decode
the messages.

Examples
--------
>>> sorted(DEFINITIONS)[:3]
['geometry_msgs/msg/PointStamped', 'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/Twist']
>>> DEFINITIONS["std_msgs/msg/Float64"]
'float64 data'
"""

from __future__ import annotations

_SEP = "=" * 80

#: The ``.msg`` text of each type this module defines, by ``pkg/Name``.
MSG: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "std_msgs/Float64": "float64 data",
    "std_msgs/MultiArrayDimension": "string label\nuint32 size\nuint32 stride",
    "std_msgs/MultiArrayLayout": "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset",
    "std_msgs/Float64MultiArray": "std_msgs/MultiArrayLayout layout\nfloat64[] data",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/PointStamped": "std_msgs/Header header\ngeometry_msgs/Point point",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "visualization_msgs/Marker": "\n".join(
        [
            "int32 ARROW=0",
            "int32 CUBE=1",
            "int32 SPHERE=2",
            "int32 CYLINDER=3",
            "int32 LINE_STRIP=4",
            "int32 LINE_LIST=5",
            "int32 CUBE_LIST=6",
            "int32 SPHERE_LIST=7",
            "int32 POINTS=8",
            "int32 TEXT_VIEW_FACING=9",
            "int32 MESH_RESOURCE=10",
            "int32 TRIANGLE_LIST=11",
            "int32 ADD=0",
            "int32 MODIFY=0",
            "int32 DELETE=2",
            "int32 DELETEALL=3",
            "std_msgs/Header header",
            "string ns",
            "int32 id",
            "int32 type",
            "int32 action",
            "geometry_msgs/Pose pose",
            "geometry_msgs/Vector3 scale",
            "std_msgs/ColorRGBA color",
            "builtin_interfaces/Duration lifetime",
            "bool frame_locked",
            "geometry_msgs/Point[] points",
            "std_msgs/ColorRGBA[] colors",
            "string text",
            "string mesh_resource",
            "bool mesh_use_embedded_materials",
        ]
    ),
    "visualization_msgs/MarkerArray": "visualization_msgs/Marker[] markers",
}


def _uses(name: str, seen: list[str]) -> list[str]:
    """The types ``name`` uses, depth first, each once (``seen`` collects them)."""
    for line in MSG[name].splitlines():
        kind = line.split()[0].split("[")[0]
        if "/" in kind and kind not in seen:
            seen.append(kind)
            _uses(kind, seen)
    return seen


def definition(name: str) -> str:
    """The concatenated definition of the type ``pkg/Name`` (its own text, then what it uses).

    Parameters
    ----------
    name : str
        A key of :data:`MSG`, e.g. ``"geometry_msgs/PoseStamped"``.

    Returns
    -------
    str
        The text an MCAP ``ros2msg`` schema holds.

    Examples
    --------
    >>> print(definition("geometry_msgs/Twist"))  # doctest: +NORMALIZE_WHITESPACE
    geometry_msgs/Vector3 linear
    geometry_msgs/Vector3 angular
    ================================================================================
    MSG: geometry_msgs/Vector3
    float64 x
    float64 y
    float64 z
    """
    parts = [MSG[name]]
    for used in _uses(name, []):
        parts += [_SEP, f"MSG: {used}", MSG[used]]
    return "\n".join(parts)


def schema_name(name: str) -> str:
    """The ROS 2 type name of ``pkg/Name``: ``pkg/msg/Name`` (what ``ros2 bag`` writes).

    Parameters
    ----------
    name : str
        ``pkg/Name``.

    Returns
    -------
    str
        ``pkg/msg/Name``.
    """
    pkg, base = name.split("/")
    return f"{pkg}/msg/{base}"


#: The message types a log's topics have: ``pkg/msg/Name`` to the concatenated definition.
DEFINITIONS: dict[str, str] = {
    schema_name(n): definition(n)
    for n in (
        "geometry_msgs/PoseStamped",
        "geometry_msgs/PointStamped",
        "geometry_msgs/Twist",
        "visualization_msgs/MarkerArray",
        "std_msgs/Float64",
        "std_msgs/Float64MultiArray",
    )
}
