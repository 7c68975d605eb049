#!/usr/bin/env python3
"""Generate the small replay test logs in fixtures/mcap/cases/ (spec/io.md 2 and 3).

Run from the repo root:  python3 tools/make_mcap_cases.py
Needs: numpy, mcap, mcap-ros2-support, mcap-ros1-support, zstandard, lz4.
Deterministic (fixed seed and clock). Writes cases/*.mcap and cases/expected.json with,
per log and frame, the expected pairing and kept points (u, v, depth), computed here with
numpy from the stored f32 point values. Every well-formed message is checked to decode with
the mcap-ros2-support / mcap-ros1-support decoders.

Cases:
  chain_packed.mcap   cdr, zstd, small chunks; tf chain with intermediate frames and a moving
                      edge below the common ancestor (interpolated); packed lidar layout
                      (x y z f32, ring u16 @12, time f64 @14, step 22); rgb8 rows padded;
                      rational_polynomial distortion
  truncated.mcap      chain_packed.mcap cut inside its last chunk
  unchunked.mcap      cdr without chunks; bgr8; equidistant; legacy PointCloud; one image
                      with header stamp 0 (the log time is used)
  ros1_lz4.mcap       ros1, lz4 chunks; mono16 at half resolution with binning 2; big-endian
                      TI layout (step 32); plumb_bob; tf/tfMessage + tf2_msgs/TFMessage
  two_cameras.mcap    two camera topics (+ a 32FC1 depth topic and /dcomplete/depth, both
                      not candidates), two camera_info namespaces; two cam0 images share a
                      stamp
  no_tf.mcap          the radar frame is not in the tf tree
  bad_messages.mcap   one PointCloud2 with z beyond point_step, one Image with short data
"""
import io
import json
import math
import os
import struct

import numpy as np
import zstandard
from mcap.reader import make_reader
from mcap.records import Schema
from mcap.writer import CompressionType, Writer
from mcap_ros1.decoder import DecoderFactory as Ros1Decoders
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "fixtures", "mcap", "cases")
SCHEMAS = os.path.join(ROOT, "fixtures", "mcap", "schemas")
T0 = 1_800_000_000_000_000_000
MS = 1_000_000
rng = np.random.default_rng(4242)

ROS2_NAMES = {"Image": "sensor_msgs/msg/Image", "CompressedImage": "sensor_msgs/msg/CompressedImage",
              "CameraInfo": "sensor_msgs/msg/CameraInfo", "PointCloud2": "sensor_msgs/msg/PointCloud2",
              "PointCloud": "sensor_msgs/msg/PointCloud", "TFMessage": "tf2_msgs/msg/TFMessage"}
ROS1_NAMES = {"Image": "sensor_msgs/Image", "CameraInfo": "sensor_msgs/CameraInfo",
              "PointCloud2": "sensor_msgs/PointCloud2", "TFMessage": "tf2_msgs/TFMessage",
              "tfMessage": "tf/tfMessage"}


# ============================================================ geometry (spec/io.md 3.4, 3.6)
def quat_rpy(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def mat(t, q):
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = t
    return m


def slerp(qa, qb, s):
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    d = float(qa @ qb)
    if d < 0:
        qb, d = -qb, -d
    if d > 0.9995:
        q = qa + s * (qb - qa)
    else:
        th = math.acos(d)
        q = (qa * math.sin((1 - s) * th) + qb * math.sin(s * th)) / math.sin(th)
    return q / np.linalg.norm(q)


OPTICAL = (-0.5, 0.5, -0.5, 0.5)


class Camera:
    def __init__(self, w, h, fx, fy, cx, cy, model, d):
        self.w, self.h, self.fx, self.fy, self.cx, self.cy, self.model, self.d = w, h, fx, fy, cx, cy, model, list(d)
        self.fold = self._fold()

    def radial(self, s):
        k = self.d + [0.0] * 8
        num = 1 + k[0] * s + k[1] * s * s + k[4] * s ** 3
        if self.model == "rational_polynomial":
            return num / (1 + k[5] * s + k[6] * s * s + k[7] * s ** 3), 1 + k[5] * s + k[6] * s * s + k[7] * s ** 3
        return num, 1.0

    def theta_d(self, th):
        k = self.d
        return th * (1 + k[0] * th ** 2 + k[1] * th ** 4 + k[2] * th ** 6 + k[3] * th ** 8)

    def _fold(self):
        if self.model == "equidistant":
            prev = 0.0
            for i in range(1, 1571):
                g = self.theta_d(0.001 * i)
                if g <= prev:
                    return 0.001 * i
                prev = g
            return math.inf
        prev = 0.0
        for i in range(1, 10001):
            r = 0.001 * i
            rad, den = self.radial(r * r)
            g = r * rad
            if g <= prev or den <= 0:
                return r
            prev = g
        return math.inf

    def project(self, p):
        """(u, v, depth) or a drop reason, for a camera-frame point."""
        x, y, z = p
        if z <= 0:
            return "behind"
        a, b = x / z, y / z
        s = a * a + b * b
        r = math.sqrt(s)
        if self.model == "equidistant":
            if math.atan(r) >= self.fold:
                return "fold"
            th = math.atan(r)
            xd, yd = (a * self.theta_d(th) / r, b * self.theta_d(th) / r) if r >= 1e-12 else (a, b)
        else:
            if r >= self.fold:
                return "fold"
            k = self.d + [0.0] * 8
            p1, p2 = k[2], k[3]
            rad, _ = self.radial(s)
            xd = a * rad + 2 * p1 * a * b + p2 * (s + 2 * a * a)
            yd = b * rad + p1 * (s + 2 * b * b) + 2 * p2 * a * b
        u, v = self.fx * xd + self.cx, self.fy * yd + self.cy
        if not (-0.5 <= u < self.w - 0.5 and -0.5 <= v < self.h - 0.5):
            return "outside"
        return (u, v, z)


class Tree:
    """Static and dynamic edges; lookup through the lowest common ancestor (spec/io.md 3.4)."""

    def __init__(self):
        self.static, self.dynamic = {}, {}

    def parent(self, c):
        return self.static.get(c, (None,))[0] or self.dynamic.get(c, (None,))[0]

    def edge(self, c, t):
        if c in self.static:
            return mat(*self.static[c][1:])
        samples = sorted(self.dynamic[c][1].items())
        for (ta, (xa, qa)), (tb, (xb, qb)) in zip(samples, samples[1:]):
            if ta <= t <= tb:
                s = (t - ta) / (tb - ta)
                return mat(np.asarray(xa) + s * (np.asarray(xb) - np.asarray(xa)), slerp(qa, qb, s))
        raise ValueError("outside samples")

    def chain(self, f):
        out = [f]
        while self.parent(out[-1]):
            out.append(self.parent(out[-1]))
        return out

    def lookup(self, cam, pts, t):
        pc = self.chain(pts)
        anc = next(f for f in self.chain(cam) if f in pc)

        def up(f):
            m = np.eye(4)
            for c in self.chain(f):
                if c == anc:
                    break
                m = self.edge(c, t) @ m
            return m
        return np.linalg.inv(up(cam)) @ up(pts)


# ============================================================ wire encoders
def schema_text(encoding, name):
    return open(os.path.join(SCHEMAS, "ros2" if encoding == "cdr" else "ros1", name + ".msg")).read()


class Ros1:
    """ROS 1 serialization of the few types used here (little-endian, packed)."""
    @staticmethod
    def s(x):
        b = x.encode()
        return struct.pack("<I", len(b)) + b

    @classmethod
    def header(cls, seq, stamp, frame):
        return struct.pack("<III", seq, stamp // 10 ** 9, stamp % 10 ** 9) + cls.s(frame)

    @classmethod
    def encode(cls, kind, m, seq):
        if kind in ("TFMessage", "tfMessage"):
            out = struct.pack("<I", len(m["transforms"]))
            for t in m["transforms"]:
                h = t["header"]
                out += cls.header(0, h["stamp"], h["frame_id"]) + cls.s(t["child_frame_id"])
                out += struct.pack("<7d", *t["t"], *t["q"])
            return out
        h = cls.header(seq, m["header"]["stamp"], m["header"]["frame_id"])
        if kind == "Image":
            return h + struct.pack("<II", m["height"], m["width"]) + cls.s(m["encoding"]) + \
                struct.pack("<BI", m["is_bigendian"], m["step"]) + struct.pack("<I", len(m["data"])) + bytes(m["data"])
        if kind == "CameraInfo":
            r = m["roi"]
            return h + struct.pack("<II", m["height"], m["width"]) + cls.s(m["distortion_model"]) + \
                struct.pack("<I", len(m["d"])) + struct.pack(f"<{len(m['d'])}d", *m["d"]) + \
                struct.pack("<9d9d12d", *m["k"], *m["r"], *m["p"]) + struct.pack("<II", m["binning_x"], m["binning_y"]) + \
                struct.pack("<IIIIB", r["x_offset"], r["y_offset"], r["height"], r["width"], r["do_rectify"])
        if kind == "PointCloud2":
            out = h + struct.pack("<II", m["height"], m["width"]) + struct.pack("<I", len(m["fields"]))
            for f in m["fields"]:
                out += cls.s(f["name"]) + struct.pack("<IBI", f["offset"], f["datatype"], f["count"])
            return out + struct.pack("<BII", m["is_bigendian"], m["point_step"], m["row_step"]) + \
                struct.pack("<I", len(m["data"])) + bytes(m["data"]) + struct.pack("<B", m["is_dense"])
        raise KeyError(kind)


def ros2_dict(kind, m):
    """Our message dicts in the field names of the ROS 2 definitions."""
    def hdr(h):
        return {"stamp": {"sec": h["stamp"] // 10 ** 9, "nanosec": h["stamp"] % 10 ** 9}, "frame_id": h["frame_id"]}
    if kind == "TFMessage":
        return {"transforms": [{"header": hdr(t["header"]), "child_frame_id": t["child_frame_id"],
                                "transform": {"translation": dict(zip("xyz", t["t"])),
                                              "rotation": dict(zip("xyzw", t["q"]))}} for t in m["transforms"]]}
    out = dict(m)
    out["header"] = hdr(m["header"])
    if kind == "PointCloud":
        out["points"] = [dict(zip("xyz", map(float, p))) for p in m["points"]]
    return out


class Log:
    def __init__(self, name, encoding="cdr", compression=CompressionType.ZSTD, chunk_size=8192, chunked=True):
        self.name, self.encoding = name, encoding
        self.buf = io.BytesIO()
        self.w = Writer(self.buf, chunk_size=chunk_size, compression=compression, use_chunking=chunked)
        self.w.start(profile="ros2" if encoding == "cdr" else "ros1", library="make_mcap_cases")
        self.channels, self.encoders, self.seq, self.schemas = {}, {}, {}, {}
        self.checks = []   # (topic, schema name, data) to decode-check

    def channel(self, topic, kind, schema_name=None):
        names = ROS2_NAMES if self.encoding == "cdr" else ROS1_NAMES
        name = schema_name or names[kind]
        text = schema_text(self.encoding, name)
        if name not in self.schemas:
            self.schemas[name] = self.w.register_schema(name, "ros2msg" if self.encoding == "cdr" else "ros1msg", text.encode())
            if self.encoding == "cdr":
                self.encoders[name] = serialize_dynamic(name, text)[name]
        self.channels[topic] = (self.w.register_channel(topic, self.encoding, self.schemas[name]), kind, name, text)

    def put(self, topic, m, log_time, raw=None):
        cid, kind, name, text = self.channels[topic]
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        if raw is None:
            raw = self.encoders[name](ros2_dict(kind, m)) if self.encoding == "cdr" else Ros1.encode(kind, m, seq)
            self.checks.append((name, text, raw))
        self.w.add_message(cid, log_time=log_time, data=raw, publish_time=log_time, sequence=seq)

    def finish(self):
        self.w.finish()
        data = self.buf.getvalue()
        factory = Ros2Decoders() if self.encoding == "cdr" else Ros1Decoders()
        for name, text, raw in self.checks:   # independent decoders must read every good message
            schema = Schema(id=self.schemas[name], name=name, data=text.encode(),
                            encoding="ros2msg" if self.encoding == "cdr" else "ros1msg")
            factory.decoder_for(self.encoding, schema)(raw)
        with open(os.path.join(OUT, self.name), "wb") as f:
            f.write(data)
        return data


# ============================================================ content helpers
def tf_msg(edges, stamp):
    return {"transforms": [{"header": {"stamp": stamp, "frame_id": p}, "child_frame_id": c, "t": list(t), "q": list(q)}
                           for p, c, t, q in edges]}


def cam_info(cam, stamp, frame, w=None, h=None, binning=0):
    return {"header": {"stamp": stamp, "frame_id": frame}, "height": h or cam.h, "width": w or cam.w,
            "distortion_model": cam.model, "d": cam.d, "k": [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
            "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "p": [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            "binning_x": binning, "binning_y": binning,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def raw_image(stamp, frame, w, h, encoding, bpp, pad, big=0):
    step = w * bpp + pad
    data = bytearray(rng.integers(0, 256, step * h, dtype=np.uint8).tobytes())
    return {"header": {"stamp": stamp, "frame_id": frame}, "height": h, "width": w, "encoding": encoding,
            "is_bigendian": big, "step": step, "data": bytes(data)}


def visible_points(cam, T_pts_cam, n):
    """n f32 points in the points frame that land well inside the image."""
    out = []
    while len(out) < n:
        z = float(rng.uniform(1.0, 20.0))
        a, b = float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.35, 0.35))
        p = (T_pts_cam @ np.array([a * z, b * z, z, 1.0]))[:3].astype(np.float32)
        if isinstance(cam.project((np.linalg.inv(T_pts_cam) @ np.append(p.astype(float), 1))[:3]), tuple):
            out.append(p)
    return out


def classify(cam, T_cam_pts, p):
    p = np.asarray(p, np.float64)
    if not np.all(np.isfinite(p)):
        return "nonfinite"
    if np.all(p == 0):
        return "zero"
    return cam.project((T_cam_pts @ np.append(p, 1.0))[:3])


def expected_frame(cam, T_cam_pts, stamp, radar_stamp, pts):
    dropped = {k: 0 for k in ("nonfinite", "zero", "behind", "fold", "outside")}
    kept = []
    for p in pts:
        c = classify(cam, T_cam_pts, p)
        if isinstance(c, str):
            dropped[c] += 1
        else:
            kept.append(list(c))
    return {"stamp_ns": stamp, "radar_stamp_ns": radar_stamp, "points_in": len(pts), "dropped": dropped, "points": kept}


def pc2(stamp, frame, pts, layout, big=False):
    """layout: 'lidar' (packed, step 22) or 'ti' (step 32)."""
    recs = b""
    e = ">" if big else "<"
    for i, p in enumerate(pts):
        if layout == "lidar":
            recs += struct.pack(e + "3fHd", *map(float, p), i % 16, 0.001 * i)
        else:
            recs += struct.pack(e + "4f2f8x", *map(float, p), 1.0, 10.0 + i, 0.5)
    if layout == "lidar":
        fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("ring", 12, 4), ("time", 14, 8)]
        step = 22
    else:
        fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 7), ("velocity", 20, 7)]
        step = 32
    return {"header": {"stamp": stamp, "frame_id": frame}, "height": 1, "width": len(pts),
            "fields": [{"name": n, "offset": o, "datatype": d, "count": 1} for n, o, d in fields],
            "is_bigendian": big, "point_step": step, "row_step": step * len(pts), "data": recs,
            "is_dense": False}


def extras():
    """A NaN point and a zero point."""
    return [np.array([np.nan, 0, 0], np.float32), np.zeros(3, np.float32)]


# ============================================================ cases
def chain_packed(expected):
    cam = Camera(64, 48, 60.0, 61.0, 31.7, 23.2, "rational_polynomial", [-0.3, 0.01, 0.001, -0.0005, 0.0, 0.02, 0.0, 0.0])
    log = Log("chain_packed.mcap", chunk_size=4096)
    for t, k in [("/tf_static", "TFMessage"), ("/tf", "TFMessage"), ("/cam/image_raw", "Image"),
                 ("/cam/camera_info", "CameraInfo"), ("/lidar/points", "PointCloud2")]:
        log.channel(t, k)
    tree = Tree()
    static = [("pan", "camera_link", (0.05, 0.0, 0.1), quat_rpy(0.0, 0.05, 0.0)),
              ("camera_link", "camera_optical_frame", (0, 0, 0), OPTICAL),
              ("base_link", "lidar_mount", (0.3, 0.0, 0.4), quat_rpy(0.0, 0.0, 0.2)),
              ("lidar_mount", "lidar", (0.0, 0.1, 0.05), quat_rpy(0.02, -0.03, -0.1))]
    for p, c, t, q in static:
        tree.static[c] = (p, t, q)
    log.put("/tf_static", tf_msg(static, T0), T0 + MS)
    tree.dynamic["pan"] = ("base_link", {})
    tree.dynamic["base_link"] = ("odom", {})
    events = []
    for i in range(40):   # base_link -> pan yaws (20 Hz), odom -> base_link drives (never evaluated)
        t = T0 + i * 50 * MS
        q = quat_rpy(0.0, 0.0, 0.4 * math.sin(i / 5.0))
        tree.dynamic["pan"][1][t] = ((0.1, 0.0, 0.5), q)
        tree.dynamic["base_link"][1][t] = ((0.2 * i, 0.0, 0.0), quat_rpy(0, 0, 0.01 * i))
        events.append((t + MS, "/tf", tf_msg([("base_link", "pan", (0.1, 0.0, 0.5), q),
                                             ("odom", "base_link", (0.2 * i, 0.0, 0.0), quat_rpy(0, 0, 0.01 * i))], t)))
    frames = []
    for i in range(6):
        stamp = T0 + 200 * MS + i * 250 * MS + 17_000 * i   # between tf samples
        T_cam_pts = tree.lookup("camera_optical_frame", "lidar", stamp)
        pts = visible_points(cam, np.linalg.inv(T_cam_pts), 6)
        beyond_fold = (np.linalg.inv(T_cam_pts) @ np.array([3.0, 0.2, 2.0, 1.0]))[:3].astype(np.float32)
        pts = pts[:3] + extras() + pts[3:] + [beyond_fold]
        rstamp = stamp + 3 * MS
        events.append((stamp + 8 * MS, "/cam/image_raw", raw_image(stamp, "camera_optical_frame", 64, 48, "rgb8", 3, 5)))
        events.append((stamp + 8 * MS + 50_000, "/cam/camera_info", cam_info(cam, stamp, "camera_optical_frame")))
        events.append((rstamp + 2 * MS, "/lidar/points", pc2(rstamp, "lidar", pts, "lidar")))
        frames.append(expected_frame(cam, T_cam_pts, stamp, rstamp, pts))
    for lt, topic, m in sorted(events, key=lambda e: e[0]):
        log.put(topic, m, lt)
    data = log.finish()
    expected["chain_packed.mcap"] = {"image_topic": "/cam/image_raw", "points_topic": "/lidar/points",
                                     "r_fold": cam.fold, "frames": frames}
    # truncated.mcap: cut inside the last chunk; only complete chunks count
    reader = make_reader(io.BytesIO(data))
    chunks = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut = chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    n = 0
    for c in complete:
        body = data[c.chunk_start_offset + 9:c.chunk_start_offset + c.chunk_length]
        # chunk: start u64, end u64, uncompressed size u64, crc u32, compression str, size u64
        clen = struct.unpack_from("<I", body, 28)[0]
        comp_size_at = 32 + clen
        recs = zstandard.ZstdDecompressor().decompress(body[comp_size_at + 8:], max_output_size=1 << 24)
        pos = 0
        while pos < len(recs):
            op, ln = struct.unpack_from("<BQ", recs, pos)
            n += op == 0x05
            pos += 9 + ln
    with open(os.path.join(OUT, "truncated.mcap"), "wb") as f:
        f.write(data[:cut])
    expected["truncated.mcap"] = {"cut": cut, "messages_read": n}


def unchunked(expected):
    cam = Camera(40, 30, 30.0, 30.5, 19.6, 14.4, "equidistant", [-0.3, 0.02, 0.0, 0.0])
    log = Log("unchunked.mcap", compression=CompressionType.NONE, chunked=False)
    for t, k in [("/tf_static", "TFMessage"), ("/front/image_raw", "Image"), ("/front/camera_info", "CameraInfo"),
                 ("/radar/legacy", "PointCloud")]:
        log.channel(t, k)
    tree = Tree()
    static = [("base_link", "front_optical", (0.2, 0.0, 0.3), (-0.5, 0.5, -0.5, 0.5)),
              ("base_link", "radar", (0.25, 0.05, 0.2), quat_rpy(0.0, 0.02, 0.05))]
    for p, c, t, q in static:
        tree.static[c] = (p, t, q)
    log.put("/tf_static", tf_msg(static, T0), T0 + MS)
    T_cam_pts = tree.lookup("front_optical", "radar", 0)
    frames = []
    for i in range(4):
        stamp = T0 + 100 * MS * (i + 1)
        lt = stamp + 5 * MS
        header_stamp = 0 if i == 2 else stamp    # unset stamp: the log time replaces it
        eff = lt if i == 2 else stamp
        pts = visible_points(cam, np.linalg.inv(T_cam_pts), 4)
        # a point far off-axis (r large): beyond theta_fold or outside
        pts.append((np.linalg.inv(T_cam_pts) @ np.array([30.0, 0.0, 1.0, 1.0]))[:3].astype(np.float32))
        rstamp = eff - 2 * MS
        log.put("/radar/legacy", {"header": {"stamp": rstamp, "frame_id": "radar"},
                                  "points": pts, "channels": [{"name": "intensity", "values": [1.0] * len(pts)}]}, rstamp + MS)
        log.put("/front/image_raw", raw_image(header_stamp, "front_optical", 40, 30, "bgr8", 3, 0), lt)
        log.put("/front/camera_info", cam_info(cam, stamp, "front_optical"), lt + 10_000)
        frames.append(expected_frame(cam, T_cam_pts, eff, rstamp, pts))
    log.finish()
    expected["unchunked.mcap"] = {"image_topic": "/front/image_raw", "points_topic": "/radar/legacy",
                                  "theta_fold": cam.fold, "stamp0_frame": 2, "frames": frames}


def ros1_lz4(expected):
    full = Camera(64, 48, 58.0, 58.5, 32.3, 23.9, "plumb_bob", [-0.15, 0.02, 0.0005, 0.0003, 0.0])
    # the images are binned 2 x 2: intrinsics at 32 x 24 (spec/io.md 2.9)
    cam = Camera(32, 24, 29.0, 29.25, 16.15, 11.95, "plumb_bob", full.d)
    log = Log("ros1_lz4.mcap", encoding="ros1", compression=CompressionType.LZ4, chunk_size=4096)
    log.channel("/tf_static", "TFMessage")
    log.channel("/tf", "tfMessage", "tf/tfMessage")
    log.channel("/usb_cam/image_mono", "Image")
    log.channel("/usb_cam/camera_info", "CameraInfo")
    log.channel("/ti_mmwave/radar_scan_pcl", "PointCloud2")
    tree = Tree()
    static = [("base_link", "usb_cam", (0.1, 0.0, 0.2), OPTICAL),
              ("base_link", "ti_mmwave", (0.12, 0.0, 0.15), quat_rpy(0.0, 0.0, 0.03))]
    for p, c, t, q in static:
        tree.static[c] = (p, t, q)
    log.put("/tf_static", tf_msg(static, T0), T0 + MS)
    T_cam_pts = tree.lookup("usb_cam", "ti_mmwave", 0)
    frames = []
    for i in range(4):
        stamp = T0 + 100 * MS * (i + 1)
        log.put("/tf", tf_msg([("odom", "base_link", (0.1 * i, 0, 0), (0, 0, 0, 1))], stamp), stamp)
        pts = visible_points(cam, np.linalg.inv(T_cam_pts), 5)
        rstamp = stamp - 7 * MS
        log.put("/ti_mmwave/radar_scan_pcl", pc2(rstamp, "ti_mmwave", pts, "ti", big=True), rstamp + 2 * MS)
        log.put("/usb_cam/image_mono", raw_image(stamp, "usb_cam", 32, 24, "mono16", 2, 4, big=1), stamp + 4 * MS)
        log.put("/usb_cam/camera_info", cam_info(full, stamp, "usb_cam", binning=2), stamp + 4 * MS + 10_000)
        frames.append(expected_frame(cam, T_cam_pts, stamp, rstamp, pts))
    log.finish()
    expected["ros1_lz4.mcap"] = {"image_topic": "/usb_cam/image_mono", "points_topic": "/ti_mmwave/radar_scan_pcl",
                                 "intrinsics": [cam.fx, cam.fy, cam.cx, cam.cy], "frames": frames}


def two_cameras(expected):
    cam = Camera(16, 12, 15.0, 15.0, 7.5, 5.5, "plumb_bob", [0.0] * 5)
    log = Log("two_cameras.mcap")
    for t, k in [("/tf_static", "TFMessage"), ("/cam0/image_raw", "Image"), ("/cam1/image_raw", "Image"),
                 ("/cam1/depth/image_raw", "Image"), ("/dcomplete/depth", "Image"), ("/cam0/camera_info", "CameraInfo"),
                 ("/cam1/camera_info", "CameraInfo"), ("/radar/points", "PointCloud2")]:
        log.channel(t, k)
    static = [("base_link", "cam0_optical", (0.1, 0.1, 0.2), OPTICAL), ("base_link", "cam1_optical", (0.1, -0.1, 0.2), OPTICAL),
              ("base_link", "radar", (0.0, 0.0, 0.1), (0, 0, 0, 1))]
    log.put("/tf_static", tf_msg(static, T0), T0 + MS)
    for i in range(3):
        stamp = T0 + 100 * MS * (i + 1)
        log.put("/radar/points", pc2(stamp, "radar", [np.array([5.0, 0.0, 0.1], np.float32)], "ti"), stamp + MS)
        for c in ("cam0", "cam1"):
            # cam0's second image repeats the first one's stamp (output name <stamp>-1)
            img_stamp = T0 + 100 * MS if (c, i) == ("cam0", 1) else stamp
            log.put(f"/{c}/image_raw", raw_image(img_stamp, f"{c}_optical", 16, 12, "rgb8", 3, 0), stamp + 2 * MS)
            log.put(f"/{c}/camera_info", cam_info(cam, stamp, f"{c}_optical"), stamp + 2 * MS)
        if i < 2:
            for t in ("/cam1/depth/image_raw", "/dcomplete/depth"):
                log.put(t, raw_image(stamp, "cam1_optical", 16, 12, "32FC1", 4, 0), stamp + 3 * MS)
    log.finish()
    expected["two_cameras.mcap"] = {"image_topics": [["/cam0/image_raw", 3], ["/cam1/image_raw", 3]],
                                    "cam0_stems": [str(T0 + 100 * MS), f"{T0 + 100 * MS}-1", str(T0 + 300 * MS)]}


def no_tf(expected):
    cam = Camera(16, 12, 15.0, 15.0, 7.5, 5.5, "plumb_bob", [0.0] * 5)
    log = Log("no_tf.mcap")
    for t, k in [("/tf_static", "TFMessage"), ("/tf", "TFMessage"), ("/camera/image_raw", "Image"),
                 ("/camera/camera_info", "CameraInfo"), ("/radar/points", "PointCloud2")]:
        log.channel(t, k)
    log.put("/tf_static", tf_msg([("base_link", "camera_link", (0.1, 0, 0.2), (0, 0, 0, 1)),
                                  ("camera_link", "camera_optical_frame", (0, 0, 0), OPTICAL)], T0), T0 + MS)
    for i in range(2):
        stamp = T0 + 100 * MS * (i + 1)
        log.put("/tf", tf_msg([("odom", "base_link", (0.1 * i, 0, 0), (0, 0, 0, 1))], stamp), stamp)
        log.put("/radar/points", pc2(stamp, "/radar_link", [np.array([5.0, 0.0, 0.1], np.float32)], "ti"), stamp + MS)
        log.put("/camera/image_raw", raw_image(stamp, "camera_optical_frame", 16, 12, "rgb8", 3, 0), stamp + 2 * MS)
        log.put("/camera/camera_info", cam_info(cam, stamp, "camera_optical_frame"), stamp + 2 * MS)
    log.finish()
    expected["no_tf.mcap"] = {
        "error": "no transform from radar_link to camera_optical_frame in /tf_static or /tf;\n"
                 "frames known: base_link, camera_link, camera_optical_frame, odom\n"
                 "edges: odom -> base_link (dynamic), base_link -> camera_link (static), "
                 "camera_link -> camera_optical_frame (static)\n"
                 "give the extrinsic with --extrinsic x,y,z,qx,qy,qz,qw (points frame -> camera frame)"}


def bad_messages(expected):
    cam = Camera(16, 12, 15.0, 15.0, 7.5, 5.5, "plumb_bob", [0.0] * 5)
    log = Log("bad_messages.mcap")
    for t, k in [("/tf_static", "TFMessage"), ("/camera/image_raw", "Image"),
                 ("/camera/camera_info", "CameraInfo"), ("/radar/points", "PointCloud2")]:
        log.channel(t, k)
    log.put("/tf_static", tf_msg([("base_link", "cam", (0, 0, 0), OPTICAL), ("base_link", "radar", (0, 0, 0), (0, 0, 0, 1))], T0), T0 + MS)
    enc_pc2 = log.encoders["sensor_msgs/msg/PointCloud2"]
    enc_img = log.encoders["sensor_msgs/msg/Image"]
    bad_radar_log = bad_image_log = None
    for i in range(4):
        stamp = T0 + 100 * MS * (i + 1)
        m = pc2(stamp, "radar", [np.array([5.0, 0.0, 0.1], np.float32)], "ti")
        if i == 1:
            m["fields"][2]["offset"] = 30          # z: 30 + 4 bytes > point_step 32
            bad_radar_log = stamp + MS
            log.put("/radar/points", None, stamp + MS, raw=enc_pc2(ros2_dict("PointCloud2", m)))
        else:
            log.put("/radar/points", m, stamp + MS)
        img = raw_image(stamp, "cam", 16, 12, "rgb8", 3, 0)
        if i == 2:
            img["data"] = img["data"][:100]         # shorter than step * height
            bad_image_log = stamp + 2 * MS
            log.put("/camera/image_raw", None, stamp + 2 * MS, raw=enc_img(ros2_dict("Image", img)))
        else:
            log.put("/camera/image_raw", img, stamp + 2 * MS)
        log.put("/camera/camera_info", cam_info(cam, stamp, "cam"), stamp + 2 * MS)
    log.finish()
    expected["bad_messages.mcap"] = {"bad_radar_log_time": bad_radar_log, "bad_image_log_time": bad_image_log}


def main():
    os.makedirs(OUT, exist_ok=True)
    expected = {}
    for case in (chain_packed, unchunked, ros1_lz4, two_cameras, no_tf, bad_messages):
        case(expected)
    with open(os.path.join(OUT, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
    for name in sorted(os.listdir(OUT)):
        print(name, os.path.getsize(os.path.join(OUT, name)))


if __name__ == "__main__":
    main()
