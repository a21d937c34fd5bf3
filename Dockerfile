# fc-companion: the MPFISMC-BL companion daemon (default command) and the bundled SITL (fc-sim).
#   docker build -t fc-companion .
#   docker run --rm --network host fc-companion                 # fc-companion run (configs/companion.yaml)
#   docker run --rm --network host fc-companion fc-sim --lockstep
# BASE: any Debian-like image with python3 (>= 3.11) and python3-venv; the default is the official
# image users pull. tests/test_docker.py builds on a Debian bookworm made with mmdebstrap.
ARG BASE=python:3.11-slim

FROM ${BASE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
# the dependencies first, at the exact versions of constraints.txt: a layer that changes only with
# pyproject.toml or the lock, not with every source edit
COPY pyproject.toml constraints.txt ./
RUN python3 -m venv /opt/venv \
 && /opt/venv/bin/python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > deps.txt \
 && /opt/venv/bin/pip install --no-cache-dir -c constraints.txt -r deps.txt
COPY README.md ./
COPY fc_companion ./fc_companion
COPY fc_common ./fc_common
COPY fc_sim ./fc_sim
COPY fc_linkem ./fc_linkem
COPY fc_testbed ./fc_testbed
RUN /opt/venv/bin/pip install --no-cache-dir --no-deps -c constraints.txt . \
 && /opt/venv/bin/pip check

FROM ${BASE}
ENV PATH=/opt/venv/bin:$PATH \
    MAVLINK20=1 \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    XDG_CACHE_HOME=/tmp/cache
COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY fc_common/configs ./configs
RUN useradd --system --uid 10001 --create-home --home-dir /home/fc fc \
 && mkdir -p /tmp/numba-cache /tmp/cache \
 && chown -R fc /tmp/numba-cache /tmp/cache
USER 10001
# compile every numba kernel fc-sim runs (plant, firmware, truth rows, disturbances) once, at build
# time, into NUMBA_CACHE_DIR: nothing compiles when fc-sim starts (tests/test_docker.py checks it);
# and the in-process flights' controller kernels (fc-companion repro, campaign)
RUN python -m fc_sim.warmup && python -m fc_companion.warmup
EXPOSE 14540/udp 14550/udp
ENTRYPOINT []
CMD ["fc-companion", "run", "--config", "/app/configs/companion.yaml"]
