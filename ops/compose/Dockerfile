# The utm image for ops/compose/compose.yaml: the package and its command line, nothing else.
# Build context: the repository root (compose.yaml sets it).
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends proj-data \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --home-dir /var/lib/utm utm
WORKDIR /opt/utm
COPY pyproject.toml README.md ./
COPY utm ./utm
COPY sim_agents ./sim_agents
COPY schemas ./schemas
RUN pip install --no-cache-dir .
USER utm
ENV UTM_DATA_DIR=/var/lib/utm
ENTRYPOINT ["utm"]
