#!/usr/bin/env python3
"""The mocap6 recordings at CMU's own 120 fps, and every 4th frame (30 fps), from the AMC files.

usage: scripts/mocap6_amc.py AMC_DIR LABEL_DIR OUT_DIR [SEQ ...]

AMC_DIR holds <seq>.amc (CMU subjects 13 and 14; github.com/michaelchughes/mocap6dataset, amc/),
LABEL_DIR its truelabels/<seq>.txt (one exercise per 10 fps block of 12 frames). Writes
OUT_DIR/r120/<seq>.{csv,labels} and OUT_DIR/r30/<seq>.{csv,labels}: the 12 channels of the 10 fps
release (root.ty, lowerback.rx, lowerback.ry, upperneck.ry, rhumerus.rz, rradius.rx, lhumerus.rz,
lradius.rx, rtibia.rx, rfoot.rx, ltibia.rx, lfoot.rx), each frame labelled with its block's
exercise; like the release, the first block is left out. Python standard library only.
"""
import os
import sys

CHANNELS = [("root", 1), ("lowerback", 0), ("lowerback", 1), ("upperneck", 1), ("rhumerus", 2),
            ("rradius", 0), ("lhumerus", 2), ("lradius", 0), ("rtibia", 0), ("rfoot", 0),
            ("ltibia", 0), ("lfoot", 0)]


def frames(path):
    """Each frame of an AMC file as {bone: [values]}."""
    frame = None
    with open(path) as f:
        for line in f:
            words = line.split()
            if not words or line.startswith((":", "#")):
                continue
            if len(words) == 1 and words[0].isdigit():
                if frame is not None:
                    yield frame
                frame = {}
            elif frame is not None:
                frame[words[0]] = [float(v) for v in words[1:]]
    if frame is not None:
        yield frame


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__.strip().splitlines()[2])
    amc_dir, label_dir, out = sys.argv[1:4]
    seqs = sys.argv[4:] or ["13_29", "13_30", "13_31", "14_06", "14_14", "14_20"]
    for rate in ("r120", "r30"):
        os.makedirs(os.path.join(out, rate), exist_ok=True)
    for seq in seqs:
        amc = os.path.join(amc_dir, f"{seq}.amc")
        if not os.path.exists(amc) or os.path.getsize(amc) == 0:
            print(f"{seq}: no {amc}, skipped", file=sys.stderr)
            continue
        rows = [[f[bone][i] for bone, i in CHANNELS] for f in frames(amc)]
        with open(os.path.join(label_dir, f"{seq}.txt")) as f:
            blocks = f.read().split()
        n = min(len(blocks), len(rows) // 12)
        rows, blocks = rows[12:12 * n], blocks[1:n]
        for rate, step in (("r120", 1), ("r30", 4)):
            with open(os.path.join(out, rate, f"{seq}.csv"), "w") as c, \
                    open(os.path.join(out, rate, f"{seq}.labels"), "w") as lab:
                for t in range(0, len(rows), step):
                    c.write(",".join(f"{v:.6g}" for v in rows[t]) + "\n")
                    lab.write(blocks[t // 12] + "\n")
        print(f"{seq}: {len(rows)} frames at 120 fps, {len(blocks)} blocks", file=sys.stderr)


if __name__ == "__main__":
    main()
