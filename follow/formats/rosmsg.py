"""ROS 2 message construction and (de)serialisation, via rosbags' typestore (ROS 2 Humble definitions).

Only plain data crosses this module: numpy arrays, floats (seconds, metres), strings.
"""

from __future__ import annotations

import functools
import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follow.frames import CameraInfo, DepthFrame, FloatArray
from follow.geometry import matrix_to_quat

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"

UR_JOINT_NAMES = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)


@functools.cache
def typestore() -> Any:
    """The shared rosbags typestore: ROS 2 Humble's message types and Foxglove's scene types
    (:mod:`follow.formats.foxglove_msgs`)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from follow.formats.foxglove_msgs import DEFINITIONS

    store = get_typestore(Stores.ROS2_HUMBLE)
    extra: dict[str, Any] = {}
    for name, text in DEFINITIONS.items():
        extra.update(get_types_from_msg(text, name))
    store.register(extra)
    return store


@functools.cache
def msgdef(typename: str) -> str:
    """The ros2msg schema text of ``typename`` with its dependencies, as MCAP's ros2msg encoding expects."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return str(text)


def serialize(msg: Any, typename: str) -> bytes:
    """CDR bytes of a message object."""
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(data: bytes | memoryview, typename: str) -> Any:
    """A message object from CDR bytes."""
    return typestore().deserialize_cdr(data, typename)


def _header(stamp_s: float, frame_id: str) -> Any:
    t = typestore().types
    ns = round(stamp_s * 1e9)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                                          nanosec=ns % 1_000_000_000),
                                    frame_id=frame_id)


def stamp_of(msg: Any) -> float:
    """Header stamp of a message in seconds."""
    return float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9


def depth_pixels(frame: DepthFrame) -> tuple[NDArray[np.uint16] | NDArray[np.float32], str]:
    """The frame's depth as stored in ROS, with its encoding: little-endian ``16UC1`` millimetres for integer depth
    (counts of another unit are rounded to mm), ``32FC1`` metres for float depth. No copy when it is already so."""
    if frame.depth.dtype == np.uint16:
        if abs(frame.depth_unit_m - 0.001) > 1e-12:
            depth = np.clip(np.rint(frame.depth.astype(np.float64) * frame.depth_unit_m * 1000.0), 0, 65535)
            mm: NDArray[np.uint16] = np.ascontiguousarray(depth.astype("<u2"))
        else:
            mm = np.ascontiguousarray(frame.depth.astype("<u2", copy=False))
        return mm, "16UC1"
    metres: NDArray[np.float32] = np.ascontiguousarray(
        (frame.depth.astype(np.float32) * np.float32(frame.depth_unit_m)).astype("<f4"))
    return metres, "32FC1"


def image_msg(frame: DepthFrame) -> Any:
    """sensor_msgs/Image: ``16UC1`` millimetres for integer depth, ``32FC1`` metres for float depth."""
    t = typestore().types
    data, encoding = depth_pixels(frame)
    h, w = data.shape
    return t[IMAGE](header=_header(frame.stamp_s, frame.info.frame_id), height=h, width=w, encoding=encoding,
                    is_bigendian=0, step=w * data.itemsize, data=data.view(np.uint8).reshape(-1))


# ---------------------------------------------------------------- CDR written directly (big depth messages)
# ROS 2 CDR, little endian: a 4-byte encapsulation header, then the fields, each aligned to its size counted from
# the end of the encapsulation header; a string is uint32 length (with its NUL), the bytes, NUL; a uint8[] is uint32
# count, the bytes. Byte-identical to rosbags' serialize_cdr for these types (tests assert it).
_CDR_LE = b"\x00\x01\x00\x00"

CdrParts = tuple[bytes, memoryview]  # the message's bytes before its data array, and the data array itself


def _cdr_pad(buf: bytearray, align: int) -> None:
    buf += b"\x00" * (-(len(buf) - len(_CDR_LE)) % align)


def _cdr_string(buf: bytearray, text: str) -> None:
    raw = text.encode()
    _cdr_pad(buf, 4)
    buf += struct.pack("<I", len(raw) + 1) + raw + b"\x00"


def _cdr_header(stamp_s: float, frame_id: str) -> bytearray:
    ns = round(stamp_s * 1e9)
    buf = bytearray(_CDR_LE)
    buf += struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000)
    _cdr_string(buf, frame_id)
    return buf


def _cdr_byte_array(buf: bytearray, n_bytes: int) -> bytes:
    _cdr_pad(buf, 4)
    buf += struct.pack("<I", n_bytes)
    return bytes(buf)


def image_cdr_parts(frame: DepthFrame) -> CdrParts:
    """sensor_msgs/Image CDR of a depth frame (as :func:`image_msg`) in two parts; the pixels are not copied."""
    data, encoding = depth_pixels(frame)
    h, w = data.shape
    buf = _cdr_header(frame.stamp_s, frame.info.frame_id)
    _cdr_pad(buf, 4)
    buf += struct.pack("<II", h, w)
    _cdr_string(buf, encoding)
    buf += b"\x00"  # is_bigendian
    _cdr_pad(buf, 4)
    buf += struct.pack("<I", w * data.itemsize)
    return _cdr_byte_array(buf, data.nbytes), memoryview(data.view(np.uint8).reshape(-1).data)


def compressed_image_cdr_parts(stamp_s: float, frame_id: str, fmt: str,
                               data: NDArray[np.uint8] | bytes) -> CdrParts:
    """sensor_msgs/CompressedImage CDR in two parts (the ``data`` bytes are not copied)."""
    view = memoryview(data.data if isinstance(data, np.ndarray) else data).cast("B")
    buf = _cdr_header(stamp_s, frame_id)
    _cdr_string(buf, fmt)
    return _cdr_byte_array(buf, view.nbytes), view


def compressed_depth_rvl_parts(frame: DepthFrame) -> CdrParts:
    """sensor_msgs/CompressedImage ``"16UC1; compressedDepth rvl"`` CDR of an integer depth frame (millimetres).

    Lossless for millimetre frames; ValueError for float (32FC1) depth, which compressedDepth would quantise.
    """
    from follow.formats import depth_codecs

    data, encoding = depth_pixels(frame)
    if encoding != "16UC1":
        raise ValueError("rvl stores 16-bit millimetres; this frame holds float metres (32FC1), which "
                         "compressedDepth can only store quantised (lossy)")
    payload = depth_codecs.compressed_depth_rvl(data.astype(np.uint16, copy=False))
    return compressed_image_cdr_parts(frame.stamp_s, frame.info.frame_id, depth_codecs.RVL_FORMAT_16UC1, payload)


def join_parts(parts: CdrParts) -> bytes:
    """The message bytes of :data:`CdrParts` (one copy)."""
    return b"".join(parts)


@functools.lru_cache(maxsize=16)
def _camera_info_cdr_template(info: CameraInfo) -> bytes:
    return serialize(camera_info_msg(info, 0.0), CAMERA_INFO)


def camera_info_cdr(info: CameraInfo, stamp_s: float) -> bytes:
    """CDR of :func:`camera_info_msg` (serialised once per intrinsics; only the stamp changes per frame)."""
    ns = round(stamp_s * 1e9)
    template = _camera_info_cdr_template(info)
    return template[:4] + struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000) + template[12:]


def camera_info_msg(info: CameraInfo, stamp_s: float) -> Any:
    """sensor_msgs/CameraInfo for a rectified depth image (identity R, P = [K | 0])."""
    t = typestore().types
    k = info.K
    p = np.zeros((3, 4))
    p[:, :3] = k
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return t[CAMERA_INFO](header=_header(stamp_s, info.frame_id), height=info.height, width=info.width,
                          distortion_model=info.distortion_model, d=np.array(info.distortion, dtype=np.float64),
                          k=k.reshape(-1), r=np.eye(3).reshape(-1), p=p.reshape(-1), binning_x=0, binning_y=0,
                          roi=roi)


def point_cdr(stamp_s: float, p_m: FloatArray, frame_id: str) -> bytes:
    """geometry_msgs/PointStamped as CDR bytes, byte-identical to :func:`point_msg` serialised (metres)."""
    buf = _cdr_header(stamp_s, frame_id)
    _cdr_pad(buf, 8)
    buf += struct.pack("<3d", float(p_m[0]), float(p_m[1]), float(p_m[2]))
    return bytes(buf)


def pose_cdr(stamp_s: float, T: FloatArray, frame_id: str) -> bytes:
    """geometry_msgs/PoseStamped as CDR bytes, byte-identical to :func:`pose_msg` serialised (metres; the
    orientation as :func:`follow.geometry.matrix_to_quat` gives it): ≈ 15× cheaper than building the message."""
    R = np.asarray(T)[:3, :3]
    qx, qy, qz, qw = matrix_to_quat(R)
    buf = _cdr_header(stamp_s, frame_id)
    _cdr_pad(buf, 8)
    buf += struct.pack("<7d", float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), float(qx), float(qy), float(qz),
                       float(qw))
    return bytes(buf)


@functools.cache
def _joint_names_cdr(names: tuple[str, ...]) -> bytes:
    """The ``name`` sequence of a JointState, as it follows a header whose end is 4-aligned."""
    buf = bytearray(struct.pack("<I", len(names)))
    for name in names:
        raw = name.encode()
        buf += struct.pack("<I", len(raw) + 1) + raw + b"\x00"
        buf += b"\x00" * (-len(buf) % 4)
    return bytes(buf)


def _cdr_doubles(buf: bytearray, values: FloatArray) -> None:
    v = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    _cdr_pad(buf, 4)
    buf += struct.pack("<I", v.size)
    if v.size:
        _cdr_pad(buf, 8)
        buf += v.tobytes()


def joint_state_cdr(stamp_s: float, q_rad: FloatArray, qd_rad_s: FloatArray | None = None,
                    names: tuple[str, ...] = UR_JOINT_NAMES) -> bytes:
    """sensor_msgs/JointState as CDR bytes, byte-identical to :func:`joint_state_msg` serialised (rad, rad/s; no
    effort): a run writes two every control period."""
    buf = _cdr_header(stamp_s, "base")
    _cdr_pad(buf, 4)
    buf += _joint_names_cdr(tuple(names))
    _cdr_doubles(buf, np.asarray(q_rad, dtype=np.float64))
    _cdr_doubles(buf, np.asarray(qd_rad_s, dtype=np.float64) if qd_rad_s is not None else np.zeros(0))
    _cdr_doubles(buf, np.zeros(0))
    return bytes(buf)


def _stamp_fields(stamps_s: FloatArray) -> NDArray[np.uint8]:
    """builtin_interfaces/Time (int32 sec, uint32 nanosec) of each stamp (s), as :func:`_cdr_header` rounds it: (n, 8)
    bytes."""
    ns = np.rint(np.asarray(stamps_s, dtype=np.float64) * 1e9).astype(np.int64)
    time = np.empty(ns.size, dtype=[("sec", "<i4"), ("nanosec", "<u4")])
    time["sec"] = ns // 1_000_000_000
    time["nanosec"] = ns % 1_000_000_000
    return time.view(np.uint8).reshape(ns.size, 8)


def _rows_from_template(template: bytes, n: int, stamps_s: FloatArray) -> NDArray[np.uint8]:
    rows = np.empty((n, len(template)), dtype=np.uint8)
    rows[:] = np.frombuffer(template, dtype=np.uint8)
    rows[:, 4:12] = _stamp_fields(stamps_s)
    return rows


def _doubles_at(rows: NDArray[np.uint8], offset: int, values: FloatArray) -> None:
    v = np.ascontiguousarray(values, dtype="<f8")
    rows[:, offset:offset + 8 * v.shape[1]] = v.view(np.uint8).reshape(rows.shape[0], 8 * v.shape[1])


def pose_cdr_rows(stamps_s: FloatArray, xyz_m: FloatArray, quat_xyzw: FloatArray, frame_id: str) -> NDArray[np.uint8]:
    """n geometry_msgs/PoseStamped at once, as CDR: (n, size) bytes, row i byte-identical to :func:`pose_cdr` of
    stamp i, position i (m) and the unit quaternion i (x, y, z, w; give it as :func:`follow.geometry.matrix_to_quat`
    does, w ≥ 0, for the same bytes)."""
    xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    template = pose_cdr(0.0, np.eye(4), frame_id)
    rows = _rows_from_template(template, xyz.shape[0], stamps_s)
    _doubles_at(rows, len(template) - 56, np.hstack((xyz, np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4))))
    return rows


@functools.cache
def _joint_state_layout(names: tuple[str, ...], with_velocity: bool) -> tuple[bytes, int, int]:
    """A JointState template of len(names) joints and where its position and velocity doubles start (bytes)."""
    k = len(names)
    marker_q = np.arange(1.0, k + 1.0) * np.pi
    marker_qd = -marker_q
    template = joint_state_cdr(0.0, marker_q, marker_qd if with_velocity else None, names)
    at_q = template.find(marker_q.astype("<f8").tobytes())
    at_qd = template.find(marker_qd.astype("<f8").tobytes()) if with_velocity else -1
    return template, at_q, at_qd


def joint_state_cdr_rows(stamps_s: FloatArray, q_rad: FloatArray, qd_rad_s: FloatArray | None = None,
                         names: tuple[str, ...] = UR_JOINT_NAMES) -> NDArray[np.uint8]:
    """n sensor_msgs/JointState at once, as CDR: (n, size) bytes, row i byte-identical to :func:`joint_state_cdr`
    of stamp i, joints i (rad) and, when given, velocities i (rad/s)."""
    q = np.asarray(q_rad, dtype=np.float64).reshape(-1, len(names))
    template, at_q, at_qd = _joint_state_layout(tuple(names), qd_rad_s is not None)
    rows = _rows_from_template(template, q.shape[0], stamps_s)
    _doubles_at(rows, at_q, q)
    if qd_rad_s is not None:
        _doubles_at(rows, at_qd, np.asarray(qd_rad_s, dtype=np.float64).reshape(-1, len(names)))
    return rows


def point_msg(stamp_s: float, p_m: FloatArray, frame_id: str) -> Any:
    """geometry_msgs/PointStamped (metres)."""
    t = typestore().types
    return t[POINT_STAMPED](header=_header(stamp_s, frame_id),
                            point=t["geometry_msgs/msg/Point"](x=float(p_m[0]), y=float(p_m[1]), z=float(p_m[2])))


def pose_msg(stamp_s: float, T: FloatArray, frame_id: str) -> Any:
    """geometry_msgs/PoseStamped from a 4×4 transform (metres; the orientation as a unit quaternion x, y, z, w with
    w ≥ 0, :func:`follow.geometry.matrix_to_quat`)."""
    t = typestore().types
    qx, qy, qz, qw = matrix_to_quat(np.asarray(T)[:3, :3])
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=t["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy), z=float(qz), w=float(qw)))
    return t[POSE_STAMPED](header=_header(stamp_s, frame_id), pose=pose)


def joint_state_msg(stamp_s: float, q_rad: FloatArray, qd_rad_s: FloatArray | None = None,
                    names: tuple[str, ...] = UR_JOINT_NAMES) -> Any:
    """sensor_msgs/JointState (rad, rad/s)."""
    t = typestore().types
    vel = np.asarray(qd_rad_s, dtype=np.float64) if qd_rad_s is not None else np.zeros(0)
    return t[JOINT_STATE](header=_header(stamp_s, "base"), name=list(names), position=np.asarray(q_rad, np.float64),
                          velocity=vel, effort=np.zeros(0))


def diagnostic_msg(name: str, message: str, values: dict[str, str], level: int = 0) -> Any:
    """diagnostic_msgs/DiagnosticStatus (level 0 OK, 1 WARN, 2 ERROR)."""
    t = typestore().types
    kv = [t["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()]
    return t[DIAGNOSTIC_STATUS](level=level, name=name, message=message,
                                hardware_id="follow", values=kv)


def pose_position(msg: Any) -> FloatArray:
    """Position (3,) of a PoseStamped, metres."""
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


def depth_from_image(msg: Any) -> tuple[np.ndarray, float]:
    """Depth array and its unit (m per count) from a sensor_msgs/Image (16UC1, mono16 or 32FC1)."""
    enc = str(msg.encoding).lower()
    h, w = int(msg.height), int(msg.width)
    raw = np.asarray(msg.data, dtype=np.uint8)
    if enc in ("16uc1", "mono16"):
        dtype, unit = (">u2" if msg.is_bigendian else "<u2"), 0.001
    elif enc == "32fc1":
        dtype, unit = (">f4" if msg.is_bigendian else "<f4"), 1.0
    else:
        raise ValueError(f"unsupported depth encoding {msg.encoding!r} (expected 16UC1, mono16 or 32FC1)")
    bpp = np.dtype(dtype).itemsize
    step = int(msg.step) if int(msg.step) else w * bpp
    if h <= 0 or w <= 0 or step < w * bpp or raw.size < step * h:
        raise ValueError(f"image data of {raw.size} bytes does not hold {w}×{h} pixels (step {step})")
    rows = raw[: step * h].reshape(h, step)[:, : w * bpp]
    depth = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    native = depth.astype(np.uint16 if bpp == 2 else np.float32)
    return native, unit


def png16_pixels(data: bytes) -> NDArray[np.generic]:
    """The pixels of a single-channel PNG (16-bit grey comes back as uint16, exactly)."""
    import io

    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.format != "PNG":
                raise ValueError(f"the payload is a {image.format} image, not a PNG")
            if image.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise ValueError(f"the PNG is {image.mode}, not 16-bit grey depth")
            return np.asarray(image)
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise ValueError(f"the PNG cannot be decoded ({type(exc).__name__}: {exc})") from None


def depth_from_compressed(msg: Any) -> tuple[np.ndarray, float]:
    """Depth array and its unit (m per count) from a sensor_msgs/CompressedImage of depth.

    Formats: ``"16UC1; compressedDepth rvl"`` / ``"… png"`` (and older ``"…; compressedDepth"``), ``32FC1``
    compressedDepth (quantised inverse depth → float32 metres), plain 16-bit ``png``. ValueError otherwise or for
    a corrupt payload.
    """
    from follow.formats import depth_codecs

    data = msg.data if isinstance(msg.data, (bytes, bytearray)) else np.asarray(msg.data, dtype=np.uint8)
    return depth_codecs.decode_compressed_depth(str(msg.format), data, png16_pixels)


def depth_from_message(msg: Any, typename: str) -> tuple[np.ndarray, float]:
    """Depth and unit from a depth Image or CompressedImage message (``typename`` says which)."""
    if typename == COMPRESSED_IMAGE:
        return depth_from_compressed(msg)
    return depth_from_image(msg)


def camera_info_from_msg(msg: Any) -> CameraInfo:
    """CameraInfo from a sensor_msgs/CameraInfo message (K gives fx, fy, cx, cy)."""
    k = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
    return CameraInfo(width=int(msg.width), height=int(msg.height), fx=float(k[0, 0]), fy=float(k[1, 1]),
                      cx=float(k[0, 2]), cy=float(k[1, 2]), frame_id=str(msg.header.frame_id) or "camera",
                      distortion_model=str(msg.distortion_model),
                      distortion=tuple(float(x) for x in np.asarray(msg.d).reshape(-1)))
