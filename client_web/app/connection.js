// The websocket shell: connects to /ws (the token as subprotocol mien.token.<token>),
// says Hello, decodes what arrives and hands it on, and reconnects with exponential
// backoff (0.5 s doubling to 10 s, with jitter) when the connection drops — each attempt
// asks for a fresh join token, so a server restart or an expired token does not strand
// the page. A close that reconnecting cannot cure (bad or expired link, full room) stops
// it and says why. It speaks the newest protocol version and steps down one when a server
// answers 4426 (version unsupported).
import { decode, decodeControl, encode, encodeControl, PROTOCOL_VERSION, SUPPORTED_VERSIONS } from "../codec.js";
import { CloseCode } from "../errors.js";
import { ApiError } from "./api.js";
import { closeMeaning, TEXT, tokenErrorText } from "./messages.js";

export const BACKOFF_S = [0.5, 1, 2, 4, 8, 10];
// A 1012 (service restart: the node is draining, docs/DEPLOY.md) is no failure: the next
// attempt goes at once, somewhere in RESTART_SPREAD_S so a node's members do not all rejoin
// in the same instant, and a load balancer sends it to another node.
export const RESTART_SPREAD_S = [0.05, 0.5];

export class Connection {
  /** `getToken()` -> Promise<join token>; `claims()` -> [{avatar_id, owner_token}];
   * handlers: onOpen(), onControl(msg), onBinary(msg, size), onStatus({state, text, fatal}). */
  constructor({ wsUrl, getToken, claims, onControl, onBinary, onStatus, onOpen }) {
    Object.assign(this, { wsUrl, getToken, claims, onControl, onBinary, onStatus, onOpen });
    this.reconnecting = false;
    this.version = PROTOCOL_VERSION;
    this.ws = null;
    this.attempt = 0;
    this.stopped = false;
    this.timer = null;
    this.everConnected = false;
    this.sentBytes = 0;
  }

  start() {
    this.stopped = false;
    this.connect();
  }

  stop() {
    this.stopped = true;
    clearTimeout(this.timer);
    if (this.ws) {
      this.ws.onclose = null;
      this.ws.close(1000, "bye");
      this.ws = null;
    }
  }

  /** Drop the current socket and connect again now (e.g. with a new face). */
  restart() {
    this.stop();
    this.attempt = 0;
    this.start();
  }

  get open() {
    return this.ws?.readyState === WebSocket.OPEN;
  }

  send(msg) {
    if (!this.open) return false;
    const bytes = encode(msg, this.version);
    this.ws.send(bytes);
    this.sentBytes += bytes.length;
    return true;
  }

  status(state, text, fatal = false) {
    this.onStatus?.({ state, text, fatal });
  }

  async connect() {
    if (this.stopped) return;
    this.status("connecting", this.everConnected ? TEXT.lost : TEXT.connecting);
    let token;
    try {
      token = await this.getToken();
    } catch (e) {
      if (e instanceof ApiError && e.status !== 0 && e.status < 500) {
        this.stopped = true;
        this.status("failed", tokenErrorText(e.status, e.code), true);
        return;
      }
      this.retry();
      return;
    }
    if (this.stopped) return;
    // the join token rides in the subprotocol list, never in the URL (URLs land in
    // proxies' access logs); the server selects "mien" (SPEC.md section 6)
    const ws = new WebSocket(this.wsUrl, ["mien", `mien.token.${token}`]);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    let joined = false; // this connection's first roster opens it
    ws.onopen = () => {
      this.onOpen?.();
      const hello = { type: "hello", version: this.version, token, claims: this.claims() };
      ws.send(encodeControl(hello));
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data === "string") {
        const msg = decodeControl(ev.data);
        if (msg.type === "roster" && !joined) {
          // Later rosters (presence changes) must not hide the "Reconnected." notice.
          joined = true;
          if (this.attempt > 0 || this.reconnecting) this.status("open", TEXT.reconnected);
          else this.status("open", TEXT.connected);
          this.attempt = 0;
          this.reconnecting = false;
          this.everConnected = true;
        }
        this.onControl?.(msg, ev.data.length);
        return;
      }
      const bytes = new Uint8Array(ev.data);
      let msg;
      try {
        msg = decode(bytes, this.version);
      } catch (e) {
        console.error("undecodable message from the server:", e.message);
        ws.close(e.code ?? 4400, "protocol error");
        return;
      }
      if (msg.type === "ping") {
        this.send({ type: "pong", nonce: msg.nonce });
        return;
      }
      this.onBinary?.(msg, bytes.length);
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      const older = SUPPORTED_VERSIONS.filter((v) => v < this.version);
      if (ev.code === CloseCode.VERSION_UNSUPPORTED && older.length) {
        this.version = Math.max(...older);
        this.connect();
        return;
      }
      const meaning = closeMeaning(ev.code, ev.reason);
      if (meaning.fatal) {
        this.stopped = true;
        this.status("failed", meaning.text, true);
        return;
      }
      this.reconnecting = this.everConnected || this.reconnecting;
      this.retry(ev.code === CloseCode.SERVICE_RESTART);
    };
  }

  /** Schedule the next attempt: backoff, or (`restart`: the server said 1012) soon. */
  retry(restart = false) {
    if (this.stopped) return;
    let delay;
    if (restart) {
      const [lo, hi] = RESTART_SPREAD_S;
      delay = (lo + Math.random() * (hi - lo)) * 1000;
      this.attempt = 1; // should that fail too, the backoff goes on from its second step
    } else {
      const base = BACKOFF_S[Math.min(this.attempt, BACKOFF_S.length - 1)];
      this.attempt += 1;
      delay = base * (0.75 + Math.random() * 0.5) * 1000;
    }
    this.status("waiting", this.everConnected ? TEXT.lost : TEXT.connecting);
    this.timer = setTimeout(() => this.connect(), delay);
  }
}
