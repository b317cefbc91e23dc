#!/usr/bin/env python3
"""Receives what `ultrapose live --vmc` sends, with python-osc's parser, and checks it as a VMC
receiver would: every datagram one OSC bundle holding /VMC/Ext/OK, /VMC/Ext/T, /VMC/Ext/Root/Pos
and a /VMC/Ext/Bone/Pos for each bone, bone names from Unity's HumanBodyBones, finite values.
Writes a summary (bundles, bones seen) as JSON; exits non-zero on the first bad datagram."""

import argparse
import json
import math
import socket
import sys
import time

from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

# Unity's HumanBodyBones (the body, head and fingers; LastBone is a delimiter, never sent)
HUMAN_BODY_BONES = set(
    "Hips LeftUpperLeg RightUpperLeg LeftLowerLeg RightLowerLeg LeftFoot RightFoot Spine Chest "
    "UpperChest Neck Head LeftShoulder RightShoulder LeftUpperArm RightUpperArm LeftLowerArm "
    "RightLowerArm LeftHand RightHand LeftToes RightToes LeftEye RightEye Jaw".split()
    + [
        f"{side}{finger}{part}"
        for side in ("Left", "Right")
        for finger in ("Thumb", "Index", "Middle", "Ring", "Little")
        for part in ("Proximal", "Intermediate", "Distal")
    ]
)


def fail(why):
    print(f"check_vmc: {why}", file=sys.stderr)
    sys.exit(1)


def check(dgram, bones):
    if not OscBundle.dgram_is_bundle(dgram):
        fail("a datagram that is not an OSC bundle")
    seen = []
    for m in OscBundle(dgram):
        if not isinstance(m, OscMessage):
            fail("a nested bundle")
        if any(isinstance(p, float) and not math.isfinite(p) for p in m.params):
            fail(f"{m.address}: a value that is not finite: {m.params}")
        seen.append(m.address)
        if m.address == "/VMC/Ext/Bone/Pos":
            name, *values = m.params
            if name not in HUMAN_BODY_BONES or len(values) != 7:
                fail(f"Bone/Pos {name!r} with {len(values)} values")
            bones.add(name)
        elif m.address == "/VMC/Ext/Root/Pos" and len(m.params) != 8:
            fail(f"Root/Pos with {len(m.params)} arguments")
    for need in ("/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos", "/VMC/Ext/Bone/Pos"):
        if need not in seen:
            fail(f"a bundle without {need}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--idle", type=float, default=3.0, help="stop this long after the last datagram")
    ap.add_argument("--wait", type=float, default=60.0, help="give up if nothing came by then")
    a = ap.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", a.port))
    sock.settimeout(0.2)
    bundles, bones, start, last = 0, set(), time.time(), None
    while True:
        now = time.time()
        if last is None and now - start > a.wait:
            fail("nothing arrived")
        if last is not None and now - last > a.idle:
            break
        try:
            dgram, _ = sock.recvfrom(65536)
        except socket.timeout:
            continue
        check(dgram, bones)
        bundles += 1
        last = time.time()
    with open(a.out, "w") as f:
        json.dump({"bundles": bundles, "bones": sorted(bones)}, f)
    print(f"check_vmc: {bundles} bundles, {len(bones)} bones")


if __name__ == "__main__":
    main()
