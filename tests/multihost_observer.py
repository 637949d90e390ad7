"""Run inside a test host: print the target's start instant (the sim time it started moving at) once it is seen
on the bus of the router at ROUTER, then exit (tests/test_multihost.py).

    python tests/multihost_observer.py ROUTER FLEET TIMEOUT_S
"""

from __future__ import annotations

import sys
import time

from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.adapters.zenoh_bus.neighbours import TargetWatch


def main(router: str, fleet: str, timeout_s: float) -> int:
    watch = TargetWatch(stale_after_s=2.0)
    deadline = time.monotonic() + timeout_s
    last = "nothing heard"
    with session.open_session(session.client_config(router)) as z, watch.attached(z, fleet):
        while time.monotonic() < deadline:
            tgt = watch.latest()
            if tgt is not None:
                last = f"target at t={tgt.t:.2f}, started={tgt.started}"
                if tgt.started:
                    print(f"target_t0 {tgt.t0!r}", flush=True)
                    return 0
            time.sleep(0.05)
    print(f"no target start within {timeout_s:g} s ({last})", flush=True)
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], float(sys.argv[3])))
