"""MAVSDK's log_files flow (MAVSDK-Python's examples/logfile_download.py) with the native binding; one JSON line.

Run as a subprocess by test_px4_geofence_clients.py: ``python client_px4_logs_native.py PORT OUT_DIR``: list the
entries, download each one into OUT_DIR.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

from mavsdk.plugins.log_files import LogFiles, LogFilesError, LogFilesResult
from native_client import first_autopilot


def main() -> None:
    port, out_dir = int(sys.argv[1]), Path(sys.argv[2])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    logs = LogFiles(s)
    try:
        entries = logs.get_entries()
    except LogFilesError as exc:
        out["error"] = str(exc)
        print(json.dumps(out), flush=True)
        m.destroy()
        return
    out["entries"] = [[e.id, e.size_bytes] for e in entries]
    done = threading.Event()
    results: list[str] = []
    for e in entries:
        path = out_dir / f"log-{e.id}.bin"

        def cb(result, progress, _ud):  # type: ignore[no-untyped-def]
            if result != LogFilesResult.NEXT:
                results.append(result.name)
                done.set()

        done.clear()
        logs.download_log_file_async(e, str(path), cb)
        done.wait(60)
    out["results"] = results
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
