// The service's stream: WebSocket to /v1/live or /v1/replay, key as the first message,
// binary track frames decoded into zero-copy typed-array views (layout: utm/web/protocol.py).

export const FLAG = { uav: 1, registered: 2, complete: 4, stale: 8, own: 16 };
const MAGIC = 0x464d5455; // "UTMF" read as a little-endian u32

/** Decode one binary frame into typed-array views over its buffer. */
export function decodeFrame(buffer) {
  const dv = new DataView(buffer);
  if (dv.getUint32(0, true) !== MAGIC) throw new Error("not a utm frame");
  const version = dv.getUint16(4, true);
  if (version !== 1) throw new Error(`unsupported frame version ${version}`);
  const n = dv.getUint32(16, true);
  let off = 32;
  const take = (Type, count) => {
    const view = new Type(buffer, off, count);
    off += count * Type.BYTES_PER_ELEMENT;
    return view;
  };
  const frame = {
    replay: (dv.getUint16(6, true) & 1) === 1,
    t: dv.getFloat64(8, true),
    n,
    nIds: dv.getUint32(20, true),
    seq: dv.getUint32(24, true),
  };
  frame.rows = take(Uint32Array, n);
  frame.pos = take(Float32Array, 3 * n);
  frame.vel = take(Float32Array, 3 * n);
  frame.radius = take(Float32Array, n);
  frame.rs = take(Float32Array, n);
  frame.age = take(Float32Array, n);
  frame.flags = take(Uint8Array, n);
  return frame;
}

/** Close codes the service uses (utm/web/session.py). */
export const CLOSE = { 4400: "bad request", 4401: "unknown or missing API key", 4403: "not allowed for this key",
  4404: "no such recording", 4503: "the monitor is not running in this service" };

/**
 * Open a stream.  `handlers`: onHello, onIds, onFrame, onStatus, onAlerts, onLink, onEnd, onClose(code, reason).
 * Returns {send(obj), close()}.
 */
export function openStream(path, key, handlers) {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}${path}`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => ws.send(JSON.stringify({ type: "auth", key }));
  ws.onmessage = (ev) => {
    if (ev.data instanceof ArrayBuffer) {
      handlers.onFrame?.(decodeFrame(ev.data));
      return;
    }
    const msg = JSON.parse(ev.data);
    switch (msg.type) {
      case "hello": handlers.onHello?.(msg); break;
      case "ids": handlers.onIds?.(msg); break;
      case "status": handlers.onStatus?.(msg); break;
      case "alerts": handlers.onAlerts?.(msg); break;
      case "link": handlers.onLink?.(msg.report); break;
      case "end": handlers.onEnd?.(); break;
      case "error": handlers.onError?.(msg); break;
      default: break;
    }
  };
  ws.onclose = (ev) => handlers.onClose?.(ev.code, ev.reason || CLOSE[ev.code] || "");
  return {
    send(obj) { if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj)); },
    close() { ws.onclose = null; ws.close(1000); },
  };
}
