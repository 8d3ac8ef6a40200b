"""The Numba kernels run once under NUMBA_BOUNDSCHECK=1 on the fuzz corpus and the slab threads.

An out-of-bounds write in a kernel then surfaces as an ``IndexError`` in this test instead of as
heap corruption in a user's process. The cache must be fresh: Numba does not key its on-disk
cache by the bounds-check flag (``test_fuzz_machinery`` shows it), so the job compiles every
kernel it touches anew, in a child process, with half the fuzz examples of the ordinary run.
The fuzz clouds are too small for the slab threads, whose later passes index rows of other
threads' rooms (tests/test_bpa_threads.py and tests/test_bpa_seam_rows.py reach them).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHECKED_FILES = ["tests/test_fuzz_clouds.py", "tests/test_fuzz_files.py",
                 "tests/test_fuzz_images.py", "tests/test_fuzz_boards.py",
                 "tests/test_bpa_threads.py", "tests/test_bpa_seam_rows.py"]


def test_fuzz_corpus_passes_with_bounds_checked_kernels(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"),
               FUZZ_EXAMPLES="0.5")
    env.pop("FUZZ_RANDOM", None)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--benchmark-disable",
         *CHECKED_FILES], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, tail
    assert " passed" in tail and "IndexError" not in tail, tail
