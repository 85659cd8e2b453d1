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
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    FINTWIN_DATA=/data
WORKDIR /opt/fintwin
COPY pyproject.toml README.md ./
COPY app app
COPY model model
COPY static static
RUN pip install . \
 && python -c "from model import Gait, simulate; simulate(Gait(), duration_s=0.05)" \
 && mkdir -p /data
VOLUME /data
EXPOSE 8000
ENTRYPOINT ["fintwin", "serve", "--host", "0.0.0.0", "--port", "8000", "--viser-port", "8080", "--data", "/data"]
CMD ["--link", "sim://"]
