# Archimede teleop: the app with its PyBullet simulation, in one image.
#   docker build -t archimede-teleop .
#   docker run --rm -p 8000:8000 -e ARCHIMEDE_TOKEN=choose-a-secret archimede-teleop
# Inside a container the server must listen beyond loopback, and the app refuses to do that
# without a token, so ARCHIMEDE_TOKEN is required.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*

# The packages and what the build reads, no tests; installed as a wheel (the page is its
# package data), then the sources are dropped: the app runs from site-packages.
WORKDIR /tmp/archimede-src
COPY pyproject.toml README.md ./
COPY kinematics ./kinematics
COPY backend ./backend
COPY description ./description
COPY sim ./sim
COPY rover_link ./rover_link
COPY recording ./recording
COPY experiments ./experiments
COPY app ./app
COPY bench ./bench
COPY frontend_assets ./frontend_assets
RUN pip install --no-cache-dir . && rm -rf /tmp/archimede-src

# The server's working directory (recordings and reports are written below it).
WORKDIR /opt/archimede

EXPOSE 8000
CMD ["archimede", "serve", "--backend", "sim", "--host", "0.0.0.0", "--port", "8000"]
