#!/usr/bin/env python3
"""Renders a cloud with normals (binary little-endian PLY as `binpick normals` writes it) as a
normal-map PNG through a pinhole camera at the origin looking down +z (a Kinect-like 525 px focal
length at 640x480). Standard library only.

    python3 scripts/render_normals.py out/demo/clean_normals.ply docs/demo_normals.png
"""
import struct
import sys
import zlib


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    n, props = 0, []
    for line in header:
        t = line.split()
        if t[:2] == ["element", "vertex"]:
            n = int(t[2])
        elif t[:1] == ["property"]:
            props.append((t[2], t[1]))
    if "format binary_little_endian 1.0" not in header:
        sys.exit("expects binary little-endian PLY")
    fmt = "<" + "".join({"float": "f", "uchar": "B", "double": "d"}[ty] for _, ty in props)
    size = struct.calcsize(fmt)
    names = [p for p, _ in props]
    rows = [dict(zip(names, struct.unpack_from(fmt, data, end + i * size))) for i in range(n)]
    return rows


def png(path, w, h, rgb):
    raw = b"".join(b"\x00" + bytes(rgb[y * w * 3:(y + 1) * w * 3]) for y in range(h))
    def chunk(tag, body):
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def main():
    rows = read_ply(sys.argv[1])
    w, h, f = 640, 480, 525.0
    depth = [float("inf")] * (w * h)
    rgb = [24] * (w * h * 3)
    for r in rows:
        x, y, z = r["x"], r["y"], r["z"]
        if not z > 0:
            continue
        u, v = int(f * x / z + w / 2), int(f * y / z + h / 2)
        for du in (0, 1):
            for dv in (0, 1):
                uu, vv = u + du, v + dv
                if 0 <= uu < w and 0 <= vv < h and z < depth[vv * w + uu]:
                    depth[vv * w + uu] = z
                    n = (r.get("nx", 0.0), r.get("ny", 0.0), r.get("nz", 0.0))
                    c = [int(max(0.0, min(1.0, 0.5 - 0.5 * a)) * 255) if a == a else 0 for a in n]
                    rgb[(vv * w + uu) * 3:(vv * w + uu) * 3 + 3] = c
    png(sys.argv[2], w, h, rgb)


main()
