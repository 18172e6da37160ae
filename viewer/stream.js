// One WebSocket to the server (a pose stream or a watched channel) that
// reconnects by itself and sends only the newest pose when the network is
// slower than the sliders: at most one pose waits for its frame, and a
// newer one replaces the pose queued behind it.

import { FrameDecoder } from './frames.js';

const MAX_BACKOFF_MS = 5000;
// A frame lost to a server error or a restart must not block sending.
const IN_FLIGHT_TIMEOUT_MS = 2000;

export class Stream {
  /**
   * `path`: `/v1/rigs/ID/stream?...` or `/v1/rigs/ID/watch?...`;
   * `onFrame(frame, message)`, `onState(state, detail)`, `onText(json)`.
   */
  constructor(api, path, { meshopt, onFrame, onState, onText }) {
    this.api = api;
    this.path = path;
    this.decoder = new FrameDecoder(meshopt);
    this.onFrame = onFrame;
    this.onState = onState;
    this.onText = onText ?? (() => {});
    this.state = 'connecting';
    this.closed = false;
    this.backoff = 250;
    this.seq = 0;
    this.pending = null; // the newest unsent message (a function of seq)
    this.inFlight = null; // { seq, at }
    this.last = null; // the last message sent, re-sent after a reconnect
    this.sentAt = new Map(); // seq → performance.now() when sent
    this.open();
  }

  setState(state, detail = '') {
    this.state = state;
    this.onState(state, detail);
  }

  open() {
    this.setState('connecting');
    const ws = new WebSocket(this.api.wsUrl(this.path), this.api.wsProtocols());
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    this.decoder.reset();
    ws.onmessage = (e) => {
      if (typeof e.data === 'string') return this.text(e.data);
      const bytes = new Uint8Array(e.data);
      let frame;
      try {
        frame = this.decoder.decode(bytes);
      } catch (err) {
        this.setState('error', `frame refused: ${err.message}`);
        return;
      }
      if (this.state !== 'live') this.setState('live');
      frame.bytes = bytes.length;
      frame.sentAt = this.sentAt.get(frame.seq);
      this.sentAt.delete(frame.seq);
      if (this.inFlight && frame.seq >= this.inFlight.seq) this.inFlight = null;
      this.onFrame(frame);
      this.flush();
    };
    ws.onopen = () => {
      this.backoff = 250;
      this.setState('live');
      this.inFlight = null;
      if (!this.pending && this.last) this.pending = this.last;
      this.flush();
    };
    ws.onerror = () => {};
    ws.onclose = (e) => {
      if (this.closed) return;
      const why = e.code === 1006 ? 'connection lost or refused' : `closed (${e.code}${e.reason ? `: ${e.reason}` : ''})`;
      this.setState('error', `${why}; reconnecting in ${(this.backoff / 1000).toFixed(1)} s`);
      setTimeout(() => this.closed || this.open(), this.backoff);
      this.backoff = Math.min(this.backoff * 2, MAX_BACKOFF_MS);
    };
  }

  text(data) {
    let msg;
    try {
      msg = JSON.parse(data);
    } catch {
      return;
    }
    // An error with an id answers a request (a raycast), not a pose.
    if (msg.type === 'error' && msg.id === undefined) {
      // The pose that caused it gets no frame: do not wait for one.
      this.inFlight = null;
      this.setState('error', msg.problem?.detail ?? 'the server refused a message');
      this.flush();
    }
    this.onText(msg);
  }

  /** Queues `make(seq)` (a stream message); sent when the last one's frame is in. */
  send(make) {
    this.pending = make;
    this.flush();
  }

  flush() {
    const ws = this.ws;
    if (!this.pending || !ws || ws.readyState !== WebSocket.OPEN) return;
    const now = performance.now();
    if (this.inFlight && now - this.inFlight.at < IN_FLIGHT_TIMEOUT_MS) return;
    const make = this.pending;
    this.pending = null;
    this.last = make;
    const seq = ++this.seq;
    ws.send(JSON.stringify(make(seq)));
    this.inFlight = { seq, at: now };
    this.sentAt.set(seq, now);
    if (this.sentAt.size > 64) this.sentAt.delete(this.sentAt.keys().next().value);
  }

  /** Sends `message` now, beside the poses (a raycast); false if not open. */
  request(message) {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN) return false;
    this.ws.send(JSON.stringify(message));
    return true;
  }

  close() {
    this.closed = true;
    this.ws?.close(1000);
    this.setState('closed');
  }
}
