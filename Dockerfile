# fintwin in a container: the dashboard and its 3D view reachable from the host on one port,
# a token required, the robot's serial device passed through.
#
#   docker build -t fintwin .
#   docker run --rm -p 8000:8000 -e FINTWIN_TOKEN=change-me fintwin
#   docker run --rm -p 8000:8000 -e FINTWIN_TOKEN=change-me \
#       --device /dev/rfcomm0 -v fintwin-data:/data fintwin --link serial:///dev/rfcomm0?baud=57600
#
# then open http://localhost:8000/dashboard/#token=change-me. The 3D view (viser) listens on
# the container's loopback only; the dashboard reaches it through port 8000 at /viser/, behind
# the same token, Host and Origin rules.
#
# BASE_IMAGE: any image with Python 3.11+ and its venv module (`python3 -m venv`). The default
# is the official Python image; CI builds on a Debian base of its own (.ci/container: Debian's
# python3 and python3-venv, made with mmdebstrap, where Docker Hub cannot be reached). fintwin
# goes into a virtual environment of its own, so a Debian base's "externally managed" Python is
# never touched.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    FINTWIN_DATA=/data PATH=/opt/venv/bin:$PATH
WORKDIR /opt/fintwin
COPY pyproject.toml README.md ./
COPY app app
COPY model model
COPY static static
RUN python3 -m venv /opt/venv \
 && pip install . \
 && python -P -c "from model import Gait, simulate; simulate(Gait(), duration_s=0.05)" \
 && mkdir -p /data
VOLUME /data
EXPOSE 8000
ENTRYPOINT ["fintwin", "serve", "--host", "0.0.0.0", "--port", "8000", "--viser-port", "8080", "--data", "/data"]
CMD ["--link", "sim://"]
