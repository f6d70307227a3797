# The HWROM image: the world server and robot processes (`hwrom world`, `hwrom robot`).
# The router is eclipse/zenoh's own image (see docker-compose.yml).
#   docker build -f deploy/Dockerfile -t hwrom:0.1.0 .
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY hwrom_net ./hwrom_net
COPY robot_agent ./robot_agent
COPY world_server ./world_server
COPY hwrom ./hwrom
RUN pip install --no-cache-dir . && mkdir -p /var/log/hwrom
# the same files docker-compose.yml mounts (so the image also runs without the mounts)
COPY deploy/zenoh/ /etc/zenoh/
COPY deploy/hwrom/ /etc/hwrom/
# a robot never listens: it is a client of its host's router
ENV HWROM_LEASE_MS=1000
ENTRYPOINT ["hwrom"]
CMD ["--help"]
