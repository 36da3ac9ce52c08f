"""Suite-wide settings: Starlette's TestClient sends ``Host: testserver``, which the daemon's
DNS-rebinding guard (``allowed_hosts``, localhost names by default) would refuse; the tests
add it through the environment, as an operator would add the bench's host name."""

from __future__ import annotations

import json
import os

os.environ.setdefault("BENCHD_ALLOWED_HOSTS",
                      json.dumps(["localhost", "127.0.0.1", "::1", "testserver"]))
