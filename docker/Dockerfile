# The turncal station service. Without --config it serves the simulated bench.
# Build from the repository root:  docker build -f docker/Dockerfile -t turncal .
FROM python:3.11-slim

# profiles/ (motion profiles, part limits) is looked up next to service/ and is not part
# of the installed package: PYTHONPATH makes turncal import from the copied source tree.
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONPATH=/app

RUN useradd --create-home --uid 10001 turncal \
    && mkdir /data \
    && chown turncal:turncal /data

WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir .

USER turncal
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=10s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=5)"]

CMD ["turncal", "serve", "--host", "0.0.0.0", "--port", "8000", "--db", "/data/turncal.sqlite"]
