#!/usr/bin/env python3
"""Print a hash of the files that go into the colcon install of injector_sim.

scripts/bootstrap.sh stores it next to the install (.build/install/.injector_sim_source_hash) and
test/conftest.py compares it, so a stale install is rebuilt instead of tested. Stdlib only.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PATTERNS = (
    'package.xml',
    'setup.py',
    'setup.cfg',
    'resource/*',
    'config/*.yaml',
    'config/*.xml',
    'launch/*.launch.py',
    'config/examples/*',
    'docs/*.md',
    'docs/*.png',
    'injector_sim/**/*.py',
)
STAMP_NAME = '.injector_sim_source_hash'


def source_hash(root: Path = ROOT) -> str:
    digest = hashlib.sha256()
    files = sorted({p for pattern in PATTERNS for p in root.glob(pattern) if p.is_file()})
    for path in files:
        if '__pycache__' in path.parts:
            continue
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b'\0')
        digest.update(path.read_bytes())
        digest.update(b'\0')
    return digest.hexdigest()


if __name__ == '__main__':
    root = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else ROOT
    print(source_hash(root))
