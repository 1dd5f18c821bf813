"""Writes the flat and boxy parts issue 16 measures on, as OBJ meshes in metres:
an L-shaped sheet bracket (8 x 4 x 2.5 cm), a flat T-piece (6 x 4.5 x 1.8 cm) and a box
(9 x 17 x 4 cm, like a sugar box). Polygons are extruded and closed with fans from a point
that sees every vertex. Usage: python3 make_parts.py OUT_DIR"""
import os
import sys


def extrude(poly, centre, depth):
    """Vertices and faces of the prism over a counter-clockwise polygon in the x-y plane."""
    n = len(poly)
    v = [(x, y, 0.0) for x, y in poly] + [(x, y, depth) for x, y in poly]
    v += [(centre[0], centre[1], 0.0), (centre[0], centre[1], depth)]
    cb, ct = 2 * n, 2 * n + 1
    f = []
    for i in range(n):
        j = (i + 1) % n
        f.append((cb, j, i))  # bottom faces -z
        f.append((ct, n + i, n + j))  # top faces +z
        f.append((i, j, n + j))  # sides face outward
        f.append((i, n + j, n + i))
    return v, f


def write(path, v, f):
    with open(path, "w") as o:
        for x, y, z in v:
            o.write(f"v {x:.6f} {y:.6f} {z:.6f}\n")
        for a, b, c in f:
            o.write(f"f {a + 1} {b + 1} {c + 1}\n")


def main(out):
    os.makedirs(out, exist_ok=True)
    t = 0.004
    bracket = [(0, 0), (0.08, 0), (0.08, t), (t, t), (t, 0.025), (0, 0.025)]
    write(f"{out}/bracket.obj", *extrude(bracket, (t / 2, t / 2), 0.04))
    tee = [(-0.0075, 0), (0.0075, 0), (0.0075, 0.03), (0.03, 0.03), (0.03, 0.045),
           (-0.03, 0.045), (-0.03, 0.03), (-0.0075, 0.03)]
    write(f"{out}/tpiece.obj", *extrude(tee, (0, 0.035), 0.018))
    box = [(0, 0), (0.09, 0), (0.09, 0.17), (0, 0.17)]
    write(f"{out}/box.obj", *extrude(box, (0.045, 0.085), 0.04))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "parts")
