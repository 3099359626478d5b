#!/usr/bin/env bash
# `make run`: the embedded deployment. API (local runner, SQLite under var/) on 127.0.0.1:8000 and the viewer on
# 127.0.0.1:8080; the demo references load into an empty database; one demo grasp request shows the whole loop.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p var
API_PORT=${TIGRASP_API_PORT:-8000}
VIEWER_PORT=${TIGRASP_VIEWER_PORT:-8080}
API="http://127.0.0.1:${API_PORT}"

# A stable admin key for this checkout, made once (var/ is not committed).
[ -s var/admin.key ] || .venv/bin/python -c "import secrets; print(secrets.token_urlsafe(32))" > var/admin.key
export TIGRASP_ADMIN_KEY
TIGRASP_ADMIN_KEY=$(cat var/admin.key)

# A port already taken would be answered by whatever holds it (another tigrasp), or moved by viser.
for port in "$API_PORT" "$VIEWER_PORT"; do
  .venv/bin/python -c "import socket, sys; socket.socket().bind(('127.0.0.1', int(sys.argv[1])))" "$port" \
    2>/dev/null || { echo "make run: port $port is in use (another tigrasp?): stop that, or set" \
                          "TIGRASP_API_PORT / TIGRASP_VIEWER_PORT" >&2; exit 1; }
done

pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true' EXIT INT TERM
.venv/bin/tigrasp serve --port "$API_PORT" > var/api.log 2>&1 &
pids+=($!)
.venv/bin/python scripts/wait_http.py "$API/health" 120 || { cat var/api.log; exit 1; }
.venv/bin/tigrasp viewer --api "$API" --port "$VIEWER_PORT" > var/viewer.log 2>&1 &
pids+=($!)

.venv/bin/python scripts/demo_request.py --api "$API" --key "$TIGRASP_ADMIN_KEY"

cat <<EOT

tigrasp is running
  API     $API   (interactive docs: $API/docs, log: var/api.log)
  viewer  http://127.0.0.1:${VIEWER_PORT}   (log: var/viewer.log)
  admin key: $TIGRASP_ADMIN_KEY   (make more keys: POST /v1/keys; roles annotator, reviewer, robot)
Ctrl-C stops both.
EOT
wait
