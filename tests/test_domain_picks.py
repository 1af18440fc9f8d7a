"""The test domains are held host-wide (support.pick_domain): a suite run with a TMPDIR of its own
(a bench's, another user's) must not pick a domain this one's graph is on. Once it did: two runs
with different TMPDIRs put their HIL graphs on one domain, and one's /plant/arm reached the other's
plant."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from support import pick_domain, release_domain

PROBE = """
import fcntl, os, sys
sys.path.insert(0, sys.argv[1])
import support
fd = os.open(support.DOMAIN_LOCK_DIR / f"{sys.argv[2]}.lock", os.O_RDONLY)
try:
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
except OSError:
    print("held")
else:
    print("free")
"""


def test_a_suite_with_another_tmpdir_sees_the_domain_this_one_holds(tmp_path):
    domain = pick_domain()
    try:
        env = {"PATH": "/usr/bin:/bin", "TMPDIR": str(tmp_path)}
        got = subprocess.run([sys.executable, "-c", PROBE, str(Path(__file__).parent), str(domain)],
                             capture_output=True, text=True, timeout=60, env=env)
        assert got.returncode == 0, got.stderr
        assert got.stdout.strip() == "held", got.stdout + got.stderr
    finally:
        release_domain(domain)
