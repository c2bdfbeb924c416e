# The turncal station service; the database lives on the named volume turncal-data.
#   docker compose -f docker/compose.yaml up --build
# The image's command serves the simulated bench (--sim), so this gives a working
# station to try the API on. API keys (printed once):
#   docker compose -f docker/compose.yaml exec turncal \
#     turncal keys create --role station --db /data/turncal.sqlite
# A real station: mount its TOML file and pass --config instead of --sim, e.g.
#     volumes:
#       - turncal-data:/data
#       - ./station.toml:/etc/turncal/station.toml:ro
#     command: ["turncal", "serve", "--host", "0.0.0.0", "--port", "8000",
#               "--db", "/data/turncal.sqlite", "--config", "/etc/turncal/station.toml"]
# and, for serial links, `devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]` with `group_add: [dialout]`.
services:
  turncal:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: turncal:latest
    init: true
    ports:
      - "8000:8000"
    volumes:
      - turncal-data:/data
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=5)
      interval: 30s
      timeout: 10s
      start_period: 30s
      retries: 3
    restart: unless-stopped

volumes:
  turncal-data:
