"""The worker process of :mod:`mocap.motioncapture_source`: libmotioncapture, isolated.

``python -m mocap.motioncapture_worker '{"type": "vicon", "cfg": {...}, "body": "quad"}'``

``motioncapture.connect`` for Vicon and OptiTrack blocks forever without a server *and holds
the GIL* while it waits, so no thread of the calling process would run again; here it can
only freeze this process, which the parent kills after its timeout. The worker asks the
kernel to kill it when its parent dies (``PR_SET_PDEATHSIG``), prints one JSON line
``{"event": "connected"}``, then one line per frame: ``P seq t x y z qw qx qy qz`` when the
body is in the frame, ``-`` when not, and every second ``B name,name,...`` (the bodies seen,
for the parent's "not in the stream" message). Any failure is one line on stderr and exit
status 1.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import signal
import sys
import time


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6").prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG


def main(argv: list[str]) -> int:
    _die_with_parent()
    spec = json.loads(argv[0])
    try:
        import motioncapture

        mc = motioncapture.connect(spec["type"], {k: str(v) for k, v in spec["cfg"].items()})
    except Exception as exc:  # the library's own message is the reason: pass it up
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    out = sys.stdout
    out.write(json.dumps({"event": "connected"}) + "\n")
    out.flush()
    body = spec["body"]
    seq = 0
    names_at = 0.0
    try:
        while True:
            mc.waitForNextFrame()
            t = time.time()
            bodies = mc.rigidBodies
            rb = bodies.get(body)
            if rb is None:
                out.write("-\n")
            else:
                p, q = rb.position, rb.rotation
                out.write(
                    f"P {seq} {t:.6f} {float(p[0])!r} {float(p[1])!r} {float(p[2])!r} "
                    f"{q.w!r} {q.x!r} {q.y!r} {q.z!r}\n"
                )
            if t >= names_at:
                names_at = t + 1.0
                out.write("B " + ",".join(sorted(bodies)) + "\n")
            out.flush()
            seq += 1
    except BrokenPipeError:  # the parent went away
        return 0
    except Exception as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
