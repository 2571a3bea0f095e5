"""Write a ROS 2 bag (rosbags' own writer) from a capture session, as a ROS robot would record it.

The tf tree: odom → body (dynamic; chosen so that gravity in {H} is the session's), body → cam0
(static, a body-mounted camera), body → nozzle (dynamic: the arm), nozzle → cam1 (dynamic here, a
camera on the end effector). Images are sensor_msgs/Image mono16 on /camN/image_raw with their
sensor_msgs/CameraInfo on /camN/camera_info; header.frame_id is the camera's optical frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from flamectl.geometry.transforms import invert, matrix_from_rotvec, quat_from_matrix
from flamectl.io.capture import Session

T_BODY_CAM0 = matrix_from_rotvec([0.3, -1.2, 0.4], [0.25, -0.1, 0.15])
OPTICAL = {"cam0": "cam0_optical_frame", "cam1": "cam1_optical_frame"}


def write_bag(
    session: Path,
    bag: Path,
    storage: str = "sqlite3",
    encoding: str = "mono16",
    camera_info: bool = True,
    connect_cam0: bool = True,
) -> Session:
    """``storage``: ``sqlite3`` or ``mcap`` (ROS 2 bag folders), ``ros1`` (a ROS 1 .bag file)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # noetic's store has no tf2_msgs: its definition, from tf2_msgs/msg/TFMessage.msg
        from rosbags.typesys import get_types_from_msg

        ts.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    t = ts.types
    Time, Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    def header(ns: int, frame: str):
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        if ros1:  # ROS 1 headers carry a sequence number
            return Header(seq=0, stamp=stamp, frame_id=frame)
        return Header(stamp=stamp, frame_id=frame)

    def tfs(ns: int, parent: str, child: str, T: np.ndarray):
        q = quat_from_matrix(T)
        return t["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )

    s = Session.open(session)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer1(bag) if ros1 else Writer(bag, version=9, storage_plugin=plugin)
    with writer as w:
        tf_c = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        static_c = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        img_c = {
            c: w.add_connection(f"/{c}/image_raw", "sensor_msgs/msg/Image", typestore=ts)
            for c in s.cameras
        }
        info_c = {
            c: w.add_connection(f"/{c}/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
            for c in s.cameras
        }

        def write(conn, ns: int, msg) -> None:
            w.write(conn, ns, serialize(msg, conn.msgtype))

        TF = t["tf2_msgs/msg/TFMessage"]
        static_parent = "body" if connect_cam0 else "elsewhere"
        write(static_c, 0, TF(transforms=[tfs(0, static_parent, OPTICAL["cam0"], T_BODY_CAM0)]))
        for f in s.frames():
            ns = round(f.t * 1e9)
            T_body_nozzle = T_BODY_CAM0 @ f.T_cam_nozzle["cam0"]
            g = f.gravity_nozzle
            R_odom_nozzle = Rotation.align_vectors([[0.0, 0.0, -1.0]], [g])[0].as_matrix()
            T_odom_body = np.eye(4)
            T_odom_body[:3, :3] = R_odom_nozzle @ T_body_nozzle[:3, :3].T
            T_odom_body[:3, 3] = [1.0 + 0.1 * f.t, 2.0, 0.5]
            write(
                tf_c,
                ns,
                TF(
                    transforms=[
                        tfs(ns, "odom", "body", T_odom_body),
                        tfs(ns, "body", "nozzle", T_body_nozzle),
                        tfs(ns, "nozzle", OPTICAL["cam1"], invert(f.T_cam_nozzle["cam1"])),
                    ]
                ),
            )
            for c, cam in s.cameras.items():
                if camera_info:
                    P = np.zeros((3, 4))
                    P[:, :3] = cam.K
                    write(
                        info_c[c],
                        ns,
                        t["sensor_msgs/msg/CameraInfo"](
                            header=header(ns, OPTICAL[c]),
                            height=cam.height,
                            width=cam.width,
                            distortion_model="plumb_bob",
                            # ROS 1 names the matrices D K R P, ROS 2 d k r p
                            **dict(
                                zip(
                                    "DKRP" if ros1 else "dkrp",
                                    (
                                        cam.dist.copy(),
                                        cam.K.ravel().copy(),
                                        np.eye(3).ravel(),
                                        P.ravel(),
                                    ),
                                    strict=True,
                                )
                            ),
                            binning_x=0,
                            binning_y=0,
                            roi=t["sensor_msgs/msg/RegionOfInterest"](
                                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
                            ),
                        ),
                    )
                counts = cv2.imread(str(f.images[c]), cv2.IMREAD_UNCHANGED)
                data = counts.astype("<u2").tobytes()
                write(
                    img_c[c],
                    ns,
                    t["sensor_msgs/msg/Image"](
                        header=header(ns, OPTICAL[c]),
                        height=counts.shape[0],
                        width=counts.shape[1],
                        encoding=encoding,
                        is_bigendian=0,
                        step=2 * counts.shape[1],
                        data=np.frombuffer(data, dtype=np.uint8).copy(),
                    ),
                )
    return s
