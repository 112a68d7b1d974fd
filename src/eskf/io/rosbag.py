"""ROS1 (``.bag``) and ROS2 (directory with ``metadata.yaml``, or ``.db3``/``.mcap``) bags.

Reads ``sensor_msgs/Imu`` messages with the pure-Python ``rosbags`` package (imported lazily).
The topic is selectable; by default the only IMU topic of the bag is used (an error lists the
candidates if there are several). Time stamps are the messages' ``header.stamp`` (exact integer
ns); ``stamp="bag"`` uses the bag's receive time instead. ``line`` holds the 1-based index of the
message on its topic.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from eskf.errors import InputError
from eskf.io._common import ImuChunk, ImuStream

__all__ = ["RosbagImuStream", "is_rosbag", "IMU_MSGTYPES"]

IMU_MSGTYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")


def is_rosbag(path) -> bool:
    """True for a ROS1 ``.bag`` file or a ROS2 bag (directory with metadata.yaml, .db3, .mcap)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").exists()
    return p.suffix in (".bag", ".db3", ".mcap")


class RosbagImuStream(ImuStream):
    """``sensor_msgs/Imu`` messages of a ROS1 or ROS2 bag as IMU chunks.

    Parameters
    ----------
    path : str or os.PathLike
        The bag (file for ROS1, directory or storage file for ROS2).
    topic : str or None
        IMU topic; None selects the only ``sensor_msgs/Imu`` topic.
    stamp : {"header", "bag"}
        Which time stamp to use.
    strict : bool
        If True, a non-finite value is an error.
    """

    def __init__(self, path, topic: str | None = None, stamp: str = "header", strict: bool = True):
        super().__init__(path=os.fspath(path), description="ROS bag")
        if stamp not in ("header", "bag"):
            raise InputError(f"unknown stamp source {stamp!r}; expected 'header' or 'bag'")
        self.topic = topic
        self.stamp = stamp
        self.strict = strict
        if not os.path.exists(self.path):
            raise InputError("file not found; expected a ROS bag", file=self.path)

    def _open(self):
        try:
            from rosbags.highlevel import AnyReader
        except ImportError:  # pragma: no cover
            raise InputError("reading bags needs the 'rosbags' package", file=self.path) from None
        p = Path(self.path)
        if p.is_file() and p.suffix in (".db3", ".mcap"):
            p = p.parent
        try:
            reader = AnyReader([p])
            reader.open()
        except Exception as exc:  # rosbags raises several unrelated types
            raise InputError(f"cannot open as a ROS bag: {exc}", file=self.path) from None
        return reader

    def topics(self) -> dict[str, tuple[str, int]]:
        """Map every topic of the bag to (message type, message count)."""
        reader = self._open()
        try:
            return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        finally:
            reader.close()

    def chunks(self, chunk_size: int = 65536) -> Iterator[ImuChunk]:
        """Yield :class:`~eskf.io.ImuChunk` blocks of up to ``chunk_size`` messages."""
        reader = self._open()
        try:
            imu = [c for c in reader.connections if c.msgtype in IMU_MSGTYPES]
            if self.topic is None:
                topics = sorted({c.topic for c in imu})
                if not topics:
                    raise InputError(
                        "no sensor_msgs/Imu topic in the bag; topics: "
                        + ", ".join(sorted({c.topic for c in reader.connections})),
                        file=self.path,
                    )
                if len(topics) > 1:
                    raise InputError(
                        f"several IMU topics {topics}; select one (--topic / input.topic)",
                        file=self.path,
                    )
                self.topic = topics[0]
            cons = [c for c in imu if c.topic == self.topic]
            if not cons:
                raise InputError(
                    f"topic {self.topic!r} has no sensor_msgs/Imu messages; IMU topics: "
                    + ", ".join(sorted({c.topic for c in imu})),
                    file=self.path,
                )
            total = sum(c.msgcount for c in cons) or 1
            t_buf, v_buf, l_buf = [], [], []
            k = 0
            for con, t_bag, raw in reader.messages(connections=cons):
                k += 1
                msg = reader.deserialize(raw, con.msgtype)
                if self.stamp == "header":
                    t = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                else:
                    t = int(t_bag)
                w, a = msg.angular_velocity, msg.linear_acceleration
                t_buf.append(t)
                v_buf.append((w.x, w.y, w.z, a.x, a.y, a.z))
                l_buf.append(k)
                if len(t_buf) >= chunk_size:
                    self.progress = k / total
                    yield self._make(t_buf, v_buf, l_buf)
                    t_buf, v_buf, l_buf = [], [], []
            if t_buf:
                self.progress = 1.0
                yield self._make(t_buf, v_buf, l_buf)
            if k == 0:
                raise InputError(f"topic {self.topic!r} has no messages", file=self.path)
            self.progress = 1.0
        finally:
            reader.close()

    def _make(self, t_buf, v_buf, l_buf) -> ImuChunk:
        vals = np.array(v_buf, dtype=np.float64).reshape(-1, 6)
        line = np.array(l_buf, dtype=np.int64)
        if self.strict and not np.isfinite(vals).all():
            r, c = np.argwhere(~np.isfinite(vals))[0]
            raise InputError(
                f"non-finite value in message {int(line[r])} on {self.topic}; expected finite",
                file=self.path,
                line=int(line[r]),
                column=int(c) + 1,
            )
        return ImuChunk(
            np.array(t_buf, dtype=np.int64), vals[:, :3].copy(), vals[:, 3:].copy(), line
        )
