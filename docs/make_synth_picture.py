"""Makes docs/synth_frame.jpg: rendered frames (rows) as intensity, DoLP, AoLP, depth and masks.

  target/release/binpick synth --mesh ../shared/data/meshes/fandisk.obj --mesh-scale 0.02 \
      --objects 12 --seed 3 --out /tmp/pic-parts
  target/release/binpick synth --preset transparent-spoofs --objects 12 --seed 3 --out /tmp/pic-glass
  for d in /tmp/pic-parts /tmp/pic-glass; do
    target/release/binpick polar $d/frames/000000/raw.png --out $d/polar --demosaic bilinear; done
  python3 docs/make_synth_picture.py /tmp/pic-parts /tmp/pic-glass
Needs numpy and Pillow.
"""
import struct
import sys

import numpy as np
from PIL import Image, ImageDraw


def read_pcd_z(path, w, h):
    # binary_compressed PCD: read through binpick? Keep it simple: use the id-aligned range
    # from normals-free depth: parse the header and LZF data.
    data = open(path, "rb").read()
    head, _, body = data.partition(b"DATA binary_compressed\n")
    csize, usize = struct.unpack("<II", body[:8])
    out = bytearray()
    src = body[8 : 8 + csize]
    i = 0
    while i < len(src):
        c = src[i]
        i += 1
        if c < 32:
            out += src[i : i + c + 1]
            i += c + 1
        else:
            ln = c >> 5
            if ln == 7:
                ln += src[i]
                i += 1
            ref = len(out) - ((c & 0x1F) << 8) - src[i] - 1
            i += 1
            for _ in range(ln + 2):
                out.append(out[ref])
                ref += 1
    n = w * h
    z = np.frombuffer(bytes(out[8 * n : 12 * n]), dtype="<f4").reshape(h, w)
    return z


def panel(d):
    f = d + "/frames/000000/"
    inten = Image.open(f + "intensity.png").convert("RGB")
    w, h = inten.size
    dolp = Image.open(d + "/polar/dolp.png").convert("RGB").resize((w, h))
    aolp = Image.open(d + "/polar/aolp.png").convert("RGB").resize((w, h))
    z = read_pcd_z(f + "cloud.pcd", w, h)
    ok = np.isfinite(z)
    lo, hi = np.percentile(z[ok], [1, 99])
    g = np.zeros((h, w, 3), np.uint8)
    v = np.clip((hi - z) / (hi - lo), 0, 1)
    v = np.nan_to_num(v)
    g[..., 0] = (255 * v).astype(np.uint8)
    g[..., 1] = (255 * v ** 0.5 * 0.8).astype(np.uint8)
    g[..., 2] = (255 * (1 - v) * 0.6).astype(np.uint8)
    g[~ok] = 0
    ids = np.array(Image.open(f + "instances.png")).astype(np.int64)
    rng = np.random.default_rng(1)
    lut = rng.integers(60, 255, size=(ids.max() + 1, 3)).astype(np.uint8)
    lut[0] = 0
    m = lut[ids]
    return [inten, dolp, aolp, Image.fromarray(g), Image.fromarray(m)]


rows = [panel(d) for d in sys.argv[1:]]
w, h = rows[0][0].size
labels = ["intensity", "DoLP", "AoLP", "depth (NaN black)", "instances"]
out = Image.new("RGB", (5 * w, len(rows) * h + 20), "white")
dr = ImageDraw.Draw(out)
for k, t in enumerate(labels):
    dr.text((k * w + 6, 4), t, fill="black")
for r, row in enumerate(rows):
    for k, im in enumerate(row):
        out.paste(im, (k * w, 20 + r * h))
out = out.resize((out.width // 2, out.height // 2))
out.save("docs/synth_frame.jpg", quality=85)
print("docs/synth_frame.jpg", out.size)
