"""Wait until a URL answers 200: ``python scripts/wait_http.py URL SECONDS``; exit 1 on time-out."""

import sys
import time

import httpx

url, limit = sys.argv[1], float(sys.argv[2])
deadline = time.monotonic() + limit
while time.monotonic() < deadline:
    try:
        if httpx.get(url, timeout=2.0).status_code == 200:
            sys.exit(0)
    except httpx.HTTPError:
        pass
    time.sleep(0.5)
print(f"{url} did not answer within {limit:.0f} s", file=sys.stderr)
sys.exit(1)
