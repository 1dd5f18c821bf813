#!/usr/bin/env bash
# Writes the seed corpus under fuzz/corpus/TARGET/: small valid inputs of every format, made
# from the fixtures and by hand, so that libFuzzer starts from files that parse.
#   bash fuzz/make_corpus.sh    (needs target/release/binpick: cargo build --release --bin binpick)
set -euo pipefail
cd "$(dirname "$0")/.."
B=${BINPICK:-target/release/binpick}
C=fuzz/corpus
rm -rf "$C" && mkdir -p $C/{pcd,ply,obj,stl,coco,cell,bpm,multipart,safetensors}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
F=fixtures/synth/fandisk/frames/000000
# Clouds: a few dozen voxels of the bundled frame in each encoding.
for e in ascii binary binary-compressed; do
  $B voxel $F/cloud.pcd $C/pcd/voxel_$e.pcd --leaf 0.06 --encoding $e >/dev/null 2>&1
done
for e in ascii binary binary-big-endian; do
  $B voxel $F/cloud.pcd $C/ply/voxel_$e.ply --leaf 0.06 --encoding $e >/dev/null 2>&1
done
python3 - "$C" <<'PY'
import struct, sys, json, zlib, pathlib
c = pathlib.Path(sys.argv[1])
# An organized 4 x 3 ASCII PCD with a NaN.
pts = ["%g %g %g" % (0.01 * i, 0.02 * j, 0.5) for j in range(3) for i in range(4)]
pts[5] = "nan nan nan"
(c / "pcd/organized_ascii.pcd").write_text(
    "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
    "WIDTH 4\nHEIGHT 3\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 12\nDATA ascii\n" + "\n".join(pts) + "\n")
# A unit cube as OBJ, PLY (ASCII) and STL (ASCII and binary).
v = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
tris = [t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
(c / "obj/cube.obj").write_text("o cube\n" + "".join("v %d %d %d\n" % p for p in v)
    + "vn 0 0 1\nvt 0 0\n" + "".join("f %d %d %d %d\n" % tuple(i + 1 for i in q) for q in quads))
(c / "ply/cube_mesh.ply").write_text(
    "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 6\nproperty list uchar int vertex_indices\nend_header\n"
    + "".join("%d %d %d\n" % p for p in v) + "".join("4 %d %d %d %d\n" % q for q in quads))
(c / "stl/cube_ascii.stl").write_text("solid cube\n" + "".join(
    "facet normal 0 0 0\nouter loop\n" + "".join("vertex %d %d %d\n" % v[i] for i in t)
    + "endloop\nendfacet\n" for t in tris) + "endsolid cube\n")
b = b"\0" * 80 + struct.pack("<I", len(tris))
for t in tris:
    b += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v[i]) for i in t) + b"\0\0"
(c / "stl/cube_binary.stl").write_bytes(b)
# The shipped network's header with its metadata and no tensors (the seed stays small).
src = sorted(pathlib.Path("fixtures/models").glob("*.safetensors"))[0].read_bytes()
n = struct.unpack("<Q", src[:8])[0]
meta = {"__metadata__": json.loads(src[8:8 + n])["__metadata__"]}
h = json.dumps(meta).encode()
(c / "safetensors/header_only.safetensors").write_bytes(struct.pack("<Q", len(h)) + h)
PY
cp fixtures/coco/gt.json fixtures/coco/polygon_gt.json fixtures/coco/pred_good.json $C/coco/
cp fixtures/cells/example.toml $C/cell/
cp fixtures/synth/fandisk/cell.toml $C/cell/synth_fandisk.toml
$B model $C/obj/cube.obj $C/bpm/cube.bpm --voxel 0.02 --mesh-scale 0.1 --model-points 500 >/dev/null
# Frame uploads: an 8 x 6 frame as PCD, and as depth with its scale.
python3 - "$C" <<'PY'
import struct, sys, zlib, pathlib
c = pathlib.Path(sys.argv[1])
def png(w, h, depth, rows):
    raw = b"".join(b"\0" + (bytes(r) if depth == 8 else b"".join(struct.pack(">H", x) for x in r)) for r in rows)
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
w, h = 8, 6
img = png(w, h, 8, [[(x * 30 + y * 10) % 256 for x in range(w)] for y in range(h)])
depth = png(w, h, 16, [[5000 + x * 10 for x in range(w)] for y in range(h)])
ids = png(w, h, 8, [[1 if x < 4 else 2 for x in range(w)] for y in range(h)])
pts = "\n".join("%g %g 0.5" % ((x + 0.5 - 4) / 20, (y + 0.5 - 3) / 20) for y in range(h) for x in range(w))
pcd = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
       "WIDTH %d\nHEIGHT %d\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n%s\n" % (w, h, w * h, pts)).encode()
def form(parts):
    out = b""
    for name, data in parts:
        out += b"--B\r\nContent-Disposition: form-data; name=\"" + name + b"\"\r\n\r\n" + data + b"\r\n"
    return out + b"--B--\r\n"
(c / "multipart/pcd.form").write_bytes(form([(b"intensity", img), (b"cloud", pcd), (b"instances", ids)]))
(c / "multipart/depth.form").write_bytes(form([(b"rgb", img), (b"depth", depth), (b"depth_scale", b"0.0001")]))
PY
du -sh $C; for d in $C/*; do echo "$(basename $d): $(ls $d | wc -l) files"; done
