# quadsat server: the REST API, the web page and the viser live view.
#
#   docker build -t quadsat .
#   docker run -p 8000:8000 -p 8080:8080 -e QUADSAT_API_TOKEN="$(openssl rand -hex 24)" -v quadsat-data:/data quadsat
#
# It listens on 0.0.0.0 inside the container, so `quadsat serve` refuses to start without
# QUADSAT_API_TOKEN (send it as "Authorization: Bearer <token>"). Runs and batches live in the
# SQLite file /data/quadsat.db: keep /data on a volume. Any QUADSAT_* setting can be passed with -e.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    QUADSAT_HOST=0.0.0.0 \
    QUADSAT_PORT=8000 \
    QUADSAT_VISER_PORT=8080 \
    QUADSAT_VISER_HOST=0.0.0.0 \
    QUADSAT_DATA_DIR=/data \
    QUADSAT_WEB_DIR=/app/web

WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim_core ./sim_core
COPY server ./server
COPY web ./web
RUN pip install . \
    && useradd --create-home --uid 10001 quadsat \
    && mkdir -p /data \
    && chown quadsat /data

USER quadsat
VOLUME ["/data"]
EXPOSE 8000 8080
CMD ["quadsat", "serve"]
