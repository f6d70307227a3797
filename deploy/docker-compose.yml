# Rendered by `python deploy/topology.py > deploy/docker-compose.yml`: edit topology.py.
# Three hosts a, b, c: a Zenoh router each (eclipse/zenoh), the world on a, two robots
# per host as clients of their host's router. See deploy/README.md.
version: '3.8'
services:
  router-a:
    image: eclipse/zenoh:1.10.2
    command:
    - -c
    - /etc/zenoh/router-a.json5
    volumes:
    - ./zenoh:/etc/zenoh:ro
    ports:
    - 7447:7447
    restart: always
  router-b:
    image: eclipse/zenoh:1.10.2
    command:
    - -c
    - /etc/zenoh/router-b.json5
    volumes:
    - ./zenoh:/etc/zenoh:ro
    ports:
    - 7448:7447
    restart: always
    depends_on:
    - router-a
  router-c:
    image: eclipse/zenoh:1.10.2
    command:
    - -c
    - /etc/zenoh/router-c.json5
    volumes:
    - ./zenoh:/etc/zenoh:ro
    ports:
    - 7449:7447
    restart: always
    depends_on:
    - router-a
    - router-b
  world:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - world
    - --scenario
    - visit
    - --society
    - demo
    - --connect
    - tcp/router-a:7447
    - --zenoh-config
    - /etc/zenoh/world.json5
    - --log-dir
    - /var/log/hwrom
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-a
    restart: on-failure
  robot-a1:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - a1
    - --society
    - demo
    - --connect
    - tcp/router-a:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-a
    - world
    restart: on-failure
  robot-a2:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - a2
    - --society
    - demo
    - --connect
    - tcp/router-a:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-a
    - world
    restart: on-failure
  robot-b1:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - b1
    - --society
    - demo
    - --connect
    - tcp/router-b:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-b
    - world
    restart: on-failure
  robot-b2:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - b2
    - --society
    - demo
    - --connect
    - tcp/router-b:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-b
    - world
    restart: on-failure
  robot-c1:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - c1
    - --society
    - demo
    - --connect
    - tcp/router-c:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-c
    - world
    restart: on-failure
  robot-c2:
    image: hwrom:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
    - robot
    - --id
    - c2
    - --society
    - demo
    - --connect
    - tcp/router-c:7447
    - --zenoh-config
    - /etc/zenoh/robot.json5
    - --profile
    - /etc/hwrom/profile.toml
    - --norms
    - /etc/hwrom/norms.toml
    - --log-dir
    - /var/log/hwrom
    - --voters
    - a1,a2,b1,b2,c1
    volumes:
    - ./zenoh:/etc/zenoh:ro
    - ./hwrom:/etc/hwrom:ro
    - logs:/var/log/hwrom
    depends_on:
    - router-c
    - world
    restart: on-failure
volumes:
  logs: {}
