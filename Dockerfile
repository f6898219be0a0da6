# The app's image: web server, worker and one-shot migrate are this image with another command
# (docker-compose.yml). Built from the repository root.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    TPMS_DATA_DIR=/data

# The code runs from /app (`python -m app` finds it in the working directory), not installed:
# migrations/ and static/ are found beside app/.
WORKDIR /app
# Headless Chromium prints the campaign reports as PDF (TPMS_CHROMIUM_PATH).
RUN apt-get update && apt-get install -y --no-install-recommends chromium \
    && rm -rf /var/lib/apt/lists/*
# Dependencies first, so a code change does not reinstall numpy, scipy and numba.
COPY pyproject.toml README.md ./
RUN mkdir app && touch app/__init__.py \
    && pip install '.[postgres,redis,s3]' \
    && pip uninstall -y tpms-dashboard && rm -r app \
    && useradd --create-home --uid 10001 tpms \
    && mkdir -p /data && chown tpms /data
COPY app ./app
COPY migrations ./migrations
COPY static ./static
COPY alembic.ini ./
# numba's machine code for the kernels, built now and kept beside them: the worker's job server
# loads it instead of compiling for ~8 s at every container start. numba uses that directory
# only if the running user can write to it (else it compiles into ~/.cache), hence the chown.
RUN python -m app.pipeline.warmup > /dev/null && chown -R tpms app/pipeline/__pycache__

USER tpms
VOLUME ["/data"]
EXPOSE 8000
# exec form: the process gets SIGTERM from `docker stop` itself and hands its jobs back.
CMD ["python", "-m", "app", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
