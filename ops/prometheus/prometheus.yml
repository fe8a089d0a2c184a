# Prometheus scrape configuration for a utm deployment (docs/metrics.md, docs/deployment.md).
# Every target is a prometheus-client exposition: the API's GET /metrics (utm serve), `utm monitor
# --metrics-port`, the bridges' --metrics-port. Host names are the compose service names
# (ops/compose/compose.yaml); with systemd (ops/systemd/) put the hosts' names here instead.
global:
  scrape_interval: 15s
  scrape_timeout: 5s
  evaluation_interval: 15s

scrape_configs:
  - job_name: utm-api
    metrics_path: /metrics
    static_configs:
      - targets: ["api:8000"]
  - job_name: utm-monitor
    metrics_path: /metrics
    static_configs:
      - targets: ["monitor:9464"]
  # A bridge started with --metrics-port 9470 --metrics-host 0.0.0.0 (utm_bridge_* metrics).
  # - job_name: utm-bridge
  #   static_configs:
  #     - targets: ["bridge-adsb:9470"]
