# handlift-server with its SQLite profile store on a named volume.
#   podman-compose -f docker/compose.yaml up -d     (or: docker compose ...)
# The image is built by scripts/docker_build.sh (localhost/handlift-server);
# `build:` lets Docker/compose build it from the repository root instead.
services:
  handlift-server:
    image: localhost/handlift-server:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "50051:50051"   # gRPC (handlift.v1, health, reflection)
      - "9464:9464"     # Prometheus /metrics
    environment:
      HANDLIFT_LISTEN: 0.0.0.0:50051
      HANDLIFT_METRICS_LISTEN: 0.0.0.0:9464
      HANDLIFT_STORE: sqlite:/var/lib/handlift/profiles.sqlite
      HANDLIFT_MAX_SESSIONS: "1024"
      HANDLIFT_IDLE_TIMEOUT: 60s
      HANDLIFT_DRAIN_TIMEOUT: 10s
      HANDLIFT_LOG_LEVEL: info
    volumes:
      - handlift-profiles:/var/lib/handlift
    # The image's HEALTHCHECK (handlift-client --health) applies; compose
    # waits for it with `depends_on: condition: service_healthy`.
    stop_signal: SIGTERM
    stop_grace_period: 15s   # > HANDLIFT_DRAIN_TIMEOUT: in-flight frames are answered
    restart: unless-stopped
    read_only: true          # everything it writes is on the volume
    tmpfs:
      - /tmp
    security_opt:
      - no-new-privileges:true
    cap_drop:
      - ALL

volumes:
  handlift-profiles:
