# fintwin in a container: the dashboard and 3D view reachable from the host, a token
# required, the robot's serial device passed through.
#
#   docker build -t fintwin .
#   docker run --rm -p 8000:8000 -p 8080:8080 -e FINTWIN_TOKEN=change-me fintwin
#   docker run --rm -p 8000:8000 -p 8080:8080 -e FINTWIN_TOKEN=change-me \
#       --device /dev/rfcomm0 -v fintwin-data:/data fintwin --link serial:///dev/rfcomm0?baud=57600
#
# then open http://localhost:8000/dashboard/#token=change-me (publish both ports with the
# same numbers: the dashboard embeds the 3D view from the port the server reports).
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
EXPOSE 8000 8080
ENTRYPOINT ["fintwin", "serve", "--host", "0.0.0.0", "--port", "8000", "--viser-port", "8080", "--data", "/data"]
CMD ["--link", "sim://"]
