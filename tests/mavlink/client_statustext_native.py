"""The texts MAVSDK's status_text subscription (native binding, mavsdk 4.x) delivers; prints one JSON line.

Run as a subprocess by test_statustext.py: ``python client_statustext_native.py PORT SECONDS``: collect every status
text for SECONDS after the autopilot is found (MAVSDK joins STATUSTEXT chunks by id / chunk_seq itself).
"""

from __future__ import annotations

import json
import sys
import threading
import time

from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot


def main() -> None:
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    m, s = first_autopilot(port, 10.0)
    tel = Telemetry(s)
    texts: list[str] = []
    lock = threading.Lock()

    def on_text(st, _ud=None):  # type: ignore[no-untyped-def]
        with lock:
            texts.append(st.text)

    tel.subscribe_status_text(on_text)
    time.sleep(seconds)
    with lock:
        print(json.dumps({"texts": texts}), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
