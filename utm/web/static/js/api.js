// REST calls to this service with the page's key (same origin; no other host is ever contacted).

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
  }
}

export function makeApi(getKey) {
  async function get(path) {
    const r = await fetch(path, { headers: { Authorization: `Bearer ${getKey()}`, Accept: "application/json" } });
    if (!r.ok) {
      let detail = r.statusText;
      try { detail = (await r.json()).detail || detail; } catch { /* not JSON */ }
      throw new ApiError(r.status, detail);
    }
    return r.json();
  }
  const id = encodeURIComponent;
  return {
    vehicle: (v) => get(`/v1/vehicles/${id(v)}`),
    link: (v) => get(`/v1/vehicles/${id(v)}/links/current`),
    certificates: (v) => get(`/v1/certifications?vehicle_id=${id(v)}&status=valid&limit=100`),
    alerts: (after = -1, limit = 1000) => get(`/v1/alerts?after=${after}&limit=${limit}`),
    recordings: () => get("/v1/recordings"),
  };
}
