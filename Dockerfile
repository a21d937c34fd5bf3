# fc-companion: the MPFISMC-BL companion daemon (default command) and the bundled SITL (fc-sim).
#   docker build -t fc-companion .
#   docker run --rm --network host fc-companion                 # fc-companion run (configs/companion.yaml)
#   docker run --rm --network host fc-companion fc-sim --lockstep
FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY fc_companion ./fc_companion
COPY fc_common ./fc_common
COPY sim ./sim
RUN python -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir .

FROM python:3.11-slim
ENV PATH=/opt/venv/bin:$PATH \
    MAVLINK20=1 \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    XDG_CACHE_HOME=/tmp/cache
COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY configs ./configs
RUN useradd --system --uid 10001 --create-home --home-dir /home/fc fc \
 && mkdir -p /tmp/numba-cache /tmp/cache \
 && chown -R fc /tmp/numba-cache /tmp/cache
USER 10001
# compile the sim's numba kernels once at build time (else ~7 s on the first start)
RUN python -c "import sim.plant as p; p.warmup()"
EXPOSE 14540/udp 14550/udp
ENTRYPOINT []
CMD ["fc-companion", "run", "--config", "/app/configs/companion.yaml"]
