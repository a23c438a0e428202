"""Run sitl_tests/ the way CI does: in a network namespace with only loopback.

    .venv/bin/python sitl_tests/run.py [pytest arguments]

ArduCopter SITL binds every interface, so the tests run inside `unshare -rn` with loopback
up (unless this process already is in such a namespace). Where the binary is absent
(ARDUPILOT_SITL, default ../shared/sitl/arducopter beside the repository) pytest runs
without a namespace and the tests report themselves skipped. The exit code is pytest's.
"""

from __future__ import annotations

import os
import shlex
import shutil
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "sitl"


def main(arguments: list[str]) -> int:
    os.chdir(ROOT)
    binary = Path(os.environ.get("ARDUPILOT_SITL", SHARED / "arducopter"))
    pytest = [sys.executable, "-m", "pytest", "-q", "sitl_tests", *arguments]
    only_loopback = {name for _i, name in socket.if_nameindex()} == {"lo"}
    if not binary.exists() or only_loopback:
        return subprocess.call(pytest)
    unshare = shutil.which("unshare")
    if unshare is None:
        print(f"sitl_tests: {binary} exists but 'unshare' (util-linux) is missing", flush=True)
        return 1
    inner = "ip link set lo up && exec " + shlex.join(pytest)
    return subprocess.call([unshare, "-rn", "sh", "-c", inner])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
