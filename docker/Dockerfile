# The turncal station service, here on the simulated bench (--sim); give a station file
# (--config, or TURNCAL_CONFIG) for hardware.
# Build from the repository root:  docker build -f docker/Dockerfile -t turncal .
FROM python:3.11-slim

# The wheel carries the profiles, part limits and dashboard as package data: the image
# runs the installed package, not the copied source tree.
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 turncal \
    && mkdir /data \
    && chown turncal:turncal /data

WORKDIR /build
COPY . /build
RUN pip install --no-cache-dir . && rm -rf /build
WORKDIR /data

USER turncal
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=10s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=5)"]

CMD ["turncal", "serve", "--sim", "--host", "0.0.0.0", "--port", "8000", "--db", "/data/turncal.sqlite"]
