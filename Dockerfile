# One image for every tigrasp process: the API (`tigrasp serve`), Celery workers (`tigrasp worker`) and the
# viewer (`tigrasp viewer`). See docker-compose.yml.
FROM python:3.11-slim

# Open3D loads libGL, libEGL, libgomp and libusb (tests/server/test_deploy.py checks its modules' list).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgl1 libegl1 libgomp1 libusb-1.0-0 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY cli cli
COPY pipeline pipeline
COPY db db
COPY server server
COPY client client
COPY web web
COPY bench bench
COPY sim sim
COPY data data
RUN pip install --no-cache-dir .

# One BLAS thread per worker process: scale with processes (--scale worker=N), not threads.
ENV TIGRASP_BLAS_THREADS=1 \
    OMP_NUM_THREADS=1 \
    PYTHONUNBUFFERED=1
RUN useradd --create-home tigrasp && mkdir -p /app/var && chown tigrasp /app/var
USER tigrasp
EXPOSE 8000 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s \
  CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')" || exit 1
CMD ["tigrasp", "serve", "--host", "0.0.0.0", "--port", "8000", "--dataset", "/app/data/dataset"]
