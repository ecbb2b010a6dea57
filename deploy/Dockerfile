# One image for every EmberSwarm role: router, world, agent, trainer, recorder, viewer.
# The entrypoint is `emberswarm`; the role is the command (`emberswarm router`, `... world`, ...).
#
# Build from the repository root (deploy/build.sh does this with a filtered context):
#   docker build -f deploy/Dockerfile -t emberswarm:latest .                                  # agent/world/... image
#   docker build -f deploy/Dockerfile --build-arg WITH_TORCH=1 -t emberswarm:train .          # + torch, for the trainer
#   docker build -f deploy/Dockerfile --build-arg BASE_IMAGE=emberswarm/base:bookworm ...     # no registry: deploy/base-image.sh
#
# Build args:
#   BASE_IMAGE       a Debian-like image with python3.11 + venv (default python:3.11-slim)
#   WITH_TORCH       1 installs the `train` extra (torch) for the trainer image; 0 (default) keeps agents small
#   TORCH_WHEELS_URL a page listing torch's wheels (deploy/build.sh serves its wheel cache on the host's
#                    loopback and builds with --network host): pip then installs torch with --no-index
#   TORCH_INDEX_URL  extra index for torch, e.g. https://download.pytorch.org/whl/cpu (CPU-only wheels)
#   PIP_INDEX_URL    another package index (mirror)
# Wheels placed in deploy/wheels/ (deploy/build.sh downloads them on the host) are used instead of an index:
# pip then runs with --no-index. Every install uses `-c constraints.txt`.
#
# Layer order: both images share every layer up to the dependencies' venv; the trainer image adds torch in
# one layer on top of it, then the application.  So torch's GBs are written once (no build-stage copy and
# no COPY --from of them), a code change rebuilds only the application layers of either image, and the
# everyday image never sees a torch wheel.
# Works with the classic builder (Docker 20.10, docker-compose 1.29) and with BuildKit.

ARG BASE_IMAGE=python:3.11-slim

# ------------------------------------------------------------------------------------------ build stage
FROM ${BASE_IMAGE} AS build
ARG PIP_INDEX_URL=
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1 PIP_ROOT_USER_ACTION=ignore
RUN python3 -m venv /opt/emberswarm
WORKDIR /src
# constraints.txt always matches; deploy/wheel[s] adds the wheel files (if any) to /src/wheels.  Only what
# the dependency install reads, so that an edit of the README or the code reuses these layers.
COPY constraints.txt pyproject.toml /src/
COPY constraints.txt deploy/wheel[s] /src/wheels/
# Dependencies first (this layer depends only on pyproject.toml, constraints.txt and the wheels).
RUN set -eu; \
    if ls /src/wheels/*.whl >/dev/null 2>&1; then SRC="--no-index --find-links /src/wheels"; else SRC=""; fi; \
    DEPS=$(/opt/emberswarm/bin/python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print(' '.join(repr(d) for d in p['dependencies']))"); \
    eval "/opt/emberswarm/bin/pip install $SRC -c constraints.txt $DEPS"
# setuptools (the build backend) goes into the venv, so the final stage installs the app offline;
# byte-compile the dependencies here, once, and make readable only what is not (a chmod -R would copy
# every file into a new layer).
RUN set -eu; \
    if ls /src/wheels/*.whl >/dev/null 2>&1; then SRC="--no-index --find-links /src/wheels"; else SRC=""; fi; \
    /opt/emberswarm/bin/pip install $SRC -c constraints.txt 'setuptools>=68' wheel; \
    /opt/emberswarm/bin/python -m compileall -q /opt/emberswarm >/dev/null || true; \
    find /opt/emberswarm \( \( -type d ! -perm -a+rx \) -o \( -type f ! -perm -a+r \) \) -exec chmod a+rX {} +

# ---------------------------------------------------------------------------------------- final stage
FROM ${BASE_IMAGE}
LABEL org.opencontainers.image.title="emberswarm" \
      org.opencontainers.image.description="EmberSwarm router/world/agent/trainer/recorder/viewer"
# A fixed non-root user (uid/gid 10001); compose may run it as the host user (EMBERSWARM_UID).
RUN echo 'ember:x:10001:10001:EmberSwarm:/home/ember:/usr/sbin/nologin' >> /etc/passwd && \
    echo 'ember:x:10001:' >> /etc/group && \
    mkdir -p /home/ember /runs /scenarios && chown 10001:10001 /home/ember /runs
# The dependencies (a layer that changes only with pyproject.toml / constraints.txt / the wheels) ...
COPY --from=build /opt/emberswarm /opt/emberswarm
# ... torch, for the trainer image only: declared here, so that the layers above are the same for both
# images (a build arg changes the cache key of every RUN after its ARG line). Not byte-compiled: minutes
# for files that a trainer imports once.
ARG WITH_TORCH=0
ARG TORCH_WHEELS_URL=
ARG TORCH_INDEX_URL=
ARG PIP_INDEX_URL=
LABEL emberswarm.torch="${WITH_TORCH}"
COPY constraints.txt pyproject.toml /tmp/train/
RUN set -eu; \
    if [ "$WITH_TORCH" = "1" ]; then \
        cd /tmp/train; \
        TORCH=$(/opt/emberswarm/bin/python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print(' '.join(repr(d) for d in p['optional-dependencies']['train']))"); \
        SRC=""; \
        if [ -n "$TORCH_WHEELS_URL" ]; then SRC="--no-index --find-links $TORCH_WHEELS_URL"; fi; \
        if [ -n "$TORCH_INDEX_URL" ]; then SRC="$SRC --extra-index-url $TORCH_INDEX_URL"; fi; \
        export no_proxy=127.0.0.1,localhost NO_PROXY=127.0.0.1,localhost PIP_DISABLE_PIP_VERSION_CHECK=1 \
            PIP_NO_CACHE_DIR=1 PIP_ROOT_USER_ACTION=ignore; \
        eval "/opt/emberswarm/bin/pip install -q $SRC -c constraints.txt $TORCH"; \
        find /opt/emberswarm \( \( -type d ! -perm -a+rx \) -o \( -type f ! -perm -a+r \) \) -exec chmod a+rX {} +; \
    fi; \
    rm -rf /tmp/train
# What does not depend on the code comes before it: the classic builder writes every instruction as a layer,
# about 10 s each on this project's fuse-overlayfs, so the metadata after the code cost a code change minutes.
COPY scenarios /scenarios
COPY deploy/healthcheck.sh /usr/local/bin/emberswarm-health
ENV PATH=/opt/emberswarm/bin:$PATH \
    PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 \
    HOME=/home/ember MPLCONFIGDIR=/tmp/matplotlib
WORKDIR /runs
EXPOSE 7447 9090 9876
ENTRYPOINT ["emberswarm"]
CMD ["--help"]
# ... then the application (small layers: a code change rebuilds only these). The MAVLink dialect module
# is generated here, because site-packages is read-only for the non-root user at run time.
COPY pyproject.toml README.md /src/
COPY core /src/core
COPY emberswarm /src/emberswarm
COPY world /src/world
COPY agent /src/agent
COPY trainer /src/trainer
COPY protocol /src/protocol
COPY comms /src/comms
COPY recording /src/recording
COPY nodes /src/nodes
RUN set -eu; \
    rm -rf /src/protocol/_generated; \
    PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PIP_ROOT_USER_ACTION=ignore \
        /opt/emberswarm/bin/pip install --no-index --no-deps --no-build-isolation -q /src; \
    rm -rf /src; \
    cd / && /opt/emberswarm/bin/python -m protocol.dialect >/dev/null; \
    /opt/emberswarm/bin/python -c "import protocol.codec, nodes.world, nodes.agent, emberswarm.cli"; \
    SP=/opt/emberswarm/lib/python3.11/site-packages; \
    /opt/emberswarm/bin/python -m compileall -q $SP/core $SP/emberswarm $SP/world $SP/agent $SP/trainer $SP/protocol $SP/comms $SP/recording $SP/nodes >/dev/null; \
    chmod -R a+rX $SP/core $SP/emberswarm $SP/world $SP/agent $SP/trainer $SP/protocol $SP/comms $SP/recording $SP/nodes; \
    rm -rf /tmp/matplotlib /home/ember/.cache /home/ember/.config
# (chmod: mkstemp wrote the dialect 0600; rm: what the imports above wrote as root under the user's HOME and
# MPLCONFIGDIR, which the user must own)
USER 10001:10001
