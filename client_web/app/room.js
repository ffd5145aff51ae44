// The room view: the connection, the room model, the stage, your controls and the
// bandwidth readout, wired together. Remote avatars animate toward what the server last
// said; your own avatar toward what you last asked for (the server's echo confirms it).
import { ManifestCache } from "../manifest.js";
import { quantiseFields } from "../quant.js";
import { Connection } from "./connection.js";
import { Controls } from "./controls.js";
import { DrivePanel } from "./drive.js";
import { mergeFields, RoomState } from "./roomstate.js";
import { Sender } from "./sender.js";
import { Stage } from "./stage.js";
import { fieldError, Studio } from "./studio.js";
import { Meter, wsOverhead } from "./stats.js";

const fmt = (bps) => (bps >= 1000 ? `${(bps / 1000).toFixed(1)} kB/s` : `${Math.round(bps)} B/s`);

export class RoomView {
  constructor(root, { api, face, link, myFace, onStatus, picker }) {
    Object.assign(this, { api, face, link, myFace, onStatus });
    this.state = new RoomState();
    this.manifestCache = new ManifestCache(); // v5: each manifest URL fetched once
    this.meter = new Meter(2);
    this.names = new Map(); // avatar id -> name
    this.watchers = [];
    const stageWrap = Object.assign(document.createElement("div"), { className: "stage" });
    const side = Object.assign(document.createElement("aside"), { className: "side" });
    this.controlsEl = Object.assign(document.createElement("div"), { id: "controls" });
    this.readoutEl = Object.assign(document.createElement("div"), { id: "readout" });
    this.pickerEl = Object.assign(document.createElement("div"), { id: "picker" });
    const share = document.createElement("div");
    share.className = "share";
    share.innerHTML = `<h2>Invite</h2><input id="invite-link" readonly aria-label="Invite link">
      <button type="button" id="copy-invite">Copy link</button>
      <label><input type="checkbox" id="no-masks"> draw without eye masks</label>
      <label><input type="checkbox" id="cutout"> faces only (no hair or shoulders)</label>
      <label class="own-only"><input type="checkbox" id="mirror-self"> show my face as in a mirror</label>
      <button type="button" id="new-room">Start a new room</button>`;
    this.driveEl = Object.assign(document.createElement("div"), { id: "drive-panel" });
    side.append(this.controlsEl, this.driveEl, this.readoutEl, share, this.pickerEl);
    const section = Object.assign(document.createElement("section"), { className: "room" });
    section.append(stageWrap, side);
    root.replaceChildren(section);
    this.stage = new Stage(stageWrap, face);
    const invite = share.querySelector("#invite-link");
    invite.value = link.invite ? location.href : "(this link holds a personal join token)";
    share.querySelector("#copy-invite").onclick = () => {
      invite.select();
      navigator.clipboard?.writeText(invite.value).catch(() => {});
    };
    share.querySelector("#no-masks").onchange = (e) => { this.stage.masking = !e.target.checked; };
    share.querySelector("#cutout").onchange = (e) => { this.stage.backdrop = !e.target.checked; };
    share.querySelector("#mirror-self").onchange = (e) => { this.controls.mirror = e.target.checked; };
    share.querySelector("#new-room").onclick = async (e) => {
      try {
        const room = await api.createRoom("Meeting");
        location.hash = `#room=${encodeURIComponent(room.id)}&invite=${encodeURIComponent(room.invite_token)}`;
      } catch (err) {
        fieldError(e.target, `The room could not be made: ${err.message}`);
      }
    };
    this.share = share;
    // your own tile as in a mirror: a 2D copy of it, flipped, laid over it (the one
    // WebGL canvas draws every tile as the others see them)
    this.mirrorEl = Object.assign(document.createElement("canvas"), { className: "mirror-tile", hidden: true });
    stageWrap.append(this.mirrorEl);
    this.echo = { sentAt: null, ms: null }; // own change sent -> back in a frame
    this.stage.onFrame = (ts, drawn) => this.frameDrawn(ts, drawn);
    this.sender = new Sender((msg) => this.conn.send(msg));
    this.controls = new Controls(this.controlsEl, face.lib, this.stage, {
      ownSlot: () => this.ownSlot(),
      members: () => [...this.state.members.values()].map((m) => ({ slot: m.slot, name: this.nameOf(m.avatarId) })),
      onChange: (fields) => this.changeOwn(fields),
    });
    this.drive = new DrivePanel(this.driveEl, { onFields: (fields) => this.changeOwn(fields) });
    this.picker = picker;
    this.conn = new Connection({
      wsUrl: `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`,
      getToken: () => this.token(),
      claims: () => (this.myFace ? [{ avatar_id: this.myFace.id, owner_token: this.myFace.owner_token }] : []),
      onControl: (msg, size) => this.control(msg, size),
      onBinary: (msg, size) => this.binary(msg, size),
      onStatus: (s) => this.onStatus(s),
      onOpen: () => {
        this.state.reset();
        this.fresh = true;
      },
    });
    this.lastSent = 0;
    this.readoutTimer = setInterval(() => this.readout(), 500);
    this.showPicker();
    this.conn.start();
    api.room(link.room).then((r) => {
      document.getElementById("room-name").textContent = r.name;
    }, () => {});
  }

  async token() {
    if (this.link.token) return this.link.token;
    const avatars = this.myFace ? [{ id: this.myFace.id, owner_token: this.myFace.owner_token }] : [];
    return (await this.api.joinToken(this.link.room, this.link.invite, avatars)).token;
  }

  /** Join again with another face (or none). */
  setFace(face) {
    this.myFace = face;
    this.showPicker();
    this.sender = new Sender((msg) => this.conn.send(msg));
    this.conn.restart();
  }

  showPicker() {
    // watching: no controls for a face you do not have
    this.controlsEl.hidden = !this.myFace;
    this.driveEl.hidden = !this.myFace;
    for (const e of this.share.querySelectorAll(".own-only")) e.hidden = !this.myFace;
    if (this.myFace) {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.id = "change-face";
      btn.textContent = "Change face";
      btn.onclick = () => this.picker(this.pickerEl, (f) => this.setFace(f));
      const edit = document.createElement("button");
      edit.type = "button";
      edit.id = "edit-face";
      edit.textContent = "Edit my fit";
      edit.onclick = () => this.openStudio();
      this.pickerEl.replaceChildren(btn, " ", edit);
    } else {
      this.picker(this.pickerEl, (f) => this.setFace(f));
    }
  }

  /** The face studio over the page, on this browser's own face; the room goes on
   * beneath it and shows a saved fit when the server announces it. */
  openStudio() {
    if (this.studio) return this.studio;
    this.studio = new Studio(document.body, {
      api: this.api, face: this.face, avatar: this.myFace,
      onClose: () => { this.studio = null; },
    });
    return this.studio;
  }

  ownSlot() {
    for (const slot of this.state.driven) if (this.state.members.has(slot)) return slot;
    return null;
  }

  nameOf(avatarId) {
    return this.names.get(avatarId) ?? avatarId.slice(0, 8);
  }

  /** Names and (when a join comes before its roster) asset URLs from the REST API. */
  async describe(avatarId) {
    const known = () => this.state.assets.has(avatarId) || this.state.manifests.has(avatarId);
    if (this.names.has(avatarId) && known()) return;
    try {
      const a = await this.api.avatar(avatarId);
      this.names.set(avatarId, a.name);
      if (!known()) this.state.assets.set(avatarId, a.assets);
    } catch (e) {
      console.warn(`avatar ${avatarId}: ${e.message}`);
    }
  }

  /** v5: the asset map of the manifest the Roster names for `avatarId`, fetched once per
   * URL (many members may share one); a manifest that cannot be had leaves the face
   * unloaded (and is tried again when the avatar is next seated). */
  async resolveAssets(avatarId) {
    const url = this.state.manifests.get(avatarId);
    if (!url || this.state.assets.has(avatarId)) return;
    this.manifestCache ??= new ManifestCache();
    try {
      this.state.resolveManifest(avatarId, url, await this.manifestCache.get(url));
    } catch (e) {
      console.warn(`avatar ${avatarId}: manifest ${url}: ${e.message}`);
    }
  }

  async seat(slot) {
    const m = this.state.members.get(slot);
    if (!m) return;
    const own = this.state.driven.has(slot);
    const label = () => `${this.nameOf(m.avatarId)}${own ? " (you)" : ""}`;
    this.stage.seat(slot, m.avatarId, label());
    await Promise.all([this.describe(m.avatarId), this.resolveAssets(m.avatarId)]);
    // the slot may have changed hands while we waited: then that join seats it. A Snapshot
    // that came meanwhile replaces the member objects but not who holds the slot, and
    // does not count it as joined, so compare the avatar, not the object (else its face
    // would never load)
    if (this.state.members.get(slot)?.avatarId !== m.avatarId) return;
    this.stage.seat(slot, m.avatarId, label());
    const assets = this.state.assets.get(m.avatarId);
    if (assets) this.stage.load(m.avatarId, assets);
    this.controls.refreshMembers();
  }

  control(msg, size) {
    this.meter.add(performance.now(), "total", size + wsOverhead(size));
    if (msg.type === "roster_update") {
      for (const slot of msg.left) this.latency?.delete(slot); // a slot's next holder is new
      this.rosterUpdate(msg);
      return;
    }
    if (msg.type === "latency") {
      // v4: driving members' link round trips to the server, in ms: the whole report
      // first, then the slots that moved, merged here (slot -> ms)
      this.latency ??= new Map();
      for (const [slot, ms] of msg.members) this.latency.set(slot, ms);
      return;
    }
    if (msg.type !== "roster") return;
    this.state.onRoster(msg);
    if (this.latency) for (const slot of [...this.latency.keys()]) if (!this.state.members.has(slot)) this.latency.delete(slot);
    const title = document.getElementById("room-name");
    if (!title.textContent) title.textContent = `room ${msg.room}`;
    for (const slot of this.state.members.keys()) this.seat(slot);
    this.resendIfFresh();
  }

  /** v3: the members that joined, and their URLs, without the whole Roster. Their joins
   * usually come in the next frame, which seats them (binary()) with these URLs; one
   * already present is seated again now, as a full Roster does, so its face loads and the
   * eye-contact choices name it. Leaves unseat with the frame, not here. */
  rosterUpdate(msg) {
    const { joined } = this.state.onRosterUpdate(msg);
    for (const slot of joined) if (this.state.members.has(slot)) this.seat(slot);
  }

  binary(msg, size) {
    const now = performance.now();
    this.meter.addMessage(now, msg, size);
    const res = this.state.onMessage(msg);
    if (this.echo.sentAt !== null && res.updated.includes(this.ownSlot())) {
      this.echo.ms = now - this.echo.sentAt;
      this.echo.sentAt = null;
    }
    if (res.requestSnapshot) this.conn.send({ type: "snapshot_request" });
    if (res.reset) {
      for (const slot of [...this.stage.tiles.keys()]) {
        if (!this.state.members.has(slot)) this.stage.unseat(slot);
      }
    }
    for (const slot of res.left) if (!this.state.members.has(slot)) this.stage.unseat(slot);
    for (const slot of res.joined) this.seat(slot);
    for (const slot of res.updated) this.retarget(slot, res.reset);
    if (res.joined.length || res.left.length) this.controls.refreshMembers();
    this.resendIfFresh(); // our own seat may come in the Snapshot or in a later join
    for (const w of this.watchers) w.received(msg, now);
  }

  /** A new connection knows nothing of our target (a restarted server, another slot):
   * once its Roster, its Snapshot and our own seat are in, send all of it again. */
  resendIfFresh() {
    const own = this.ownSlot();
    if (!this.fresh || !this.state.synced || own === null) return;
    this.fresh = false;
    this.sender.rebase(own);
    this.retarget(own);
  }

  /** Own slot: the server's state overlaid with what we asked for. */
  retarget(slot, snap = false) {
    const m = this.state.members.get(slot);
    if (!m) return;
    let fields = m.fields;
    if (this.state.driven.has(slot)) {
      fields = mergeFields(fields, quantiseFields(this.sender.desired.get(slot) ?? {}));
    }
    this.stage.setTarget(slot, fields, snap);
  }

  changeOwn(fields) {
    const slot = this.ownSlot();
    if (slot === null) return;
    this.echo.sentAt ??= performance.now();
    this.sender.set(slot, fields);
    this.retarget(slot);
  }

  frameDrawn(ts, drawn) {
    this.drawMirror();
    for (const w of this.watchers) w.drawn(ts, drawn);
  }

  drawMirror() {
    const own = this.ownSlot();
    const t = own === null ? null : this.stage.tiles.get(own);
    const on = this.controls.mirror && t?.rect && this.stage.gpu.has(t.avatarId);
    this.mirrorEl.hidden = !on;
    if (!on) return;
    const { x, y, size } = t.rect;
    const r = this.stage.cssRect(own);
    if (this.mirrorEl.width !== size) this.mirrorEl.width = this.mirrorEl.height = size;
    Object.assign(this.mirrorEl.style, { left: `${r.x}px`, top: `${r.y}px`, width: `${r.size}px`, height: `${r.size}px` });
    const ctx = this.mirrorEl.getContext("2d");
    ctx.setTransform(-1, 0, 0, 1, size, 0);
    ctx.clearRect(0, 0, size, size);
    ctx.drawImage(this.stage.canvas, x, y, size, size, 0, 0, size, size);
  }

  readout() {
    const now = performance.now();
    const { total, bySlot } = this.meter.rates(now);
    const sent = this.conn.sentBytes - this.lastSent;
    this.lastSent = this.conn.sentBytes;
    // your own link's round trip as the server reports it (known while you drive a face)
    const mine = [...this.state.driven].map((s) => this.latency?.get(s)).find((v) => v !== undefined);
    const rows = [...this.state.members.values()].map((m) => {
      const bps = bySlot.get(m.slot) ?? 0;
      const t = this.stage.tiles.get(m.slot);
      // latency: for your own face, measured (a change sent until the server's frame brings
      // it back); for another's, estimated from the server's v4 Latency report
      const own = this.state.driven.has(m.slot);
      const { text: lat, title } = own
        ? { text: this.echo.ms !== null ? `${Math.round(this.echo.ms)} ms` : "—", title: "your change, there and back" }
        : otherLatency(this.latency?.get(m.slot), mine);
      if (t) t.labelEl.querySelector(".rate").textContent = lat !== "—" ? `${fmt(bps)} · ${lat}` : fmt(bps);
      return `<tr data-slot="${m.slot}"><td>${escape(this.nameOf(m.avatarId))}</td><td class="bps">${fmt(bps)}</td><td class="latency" title="${title}">${lat}</td></tr>`;
    });
    this.readoutEl.innerHTML = `<h2>Bandwidth</h2><table>
      <thead><tr><th>avatar</th><th>received</th><th>latency</th></tr></thead>
      <tbody>${rows.join("")}</tbody>
      <tfoot><tr><th>total in</th><td id="total-bps">${fmt(total)}</td><td></td></tr>
      <tr><th>you send</th><td id="sent-bps">${fmt(sent * 2)}</td><td></td></tr></tfoot></table>`;
  }
}

/** Another member's latency cell from the server's report: the one-way delay from their
 * change to your screen is about half their round trip to the server plus half yours,
 * (rtt_sender + rtt_you) / 2 (the server's frame pacing, a tick at most, comes on top).
 * Your own round trip is only reported while you drive a face; watching, it is left out. */
export function otherLatency(theirs, mine) {
  if (theirs === undefined) return { text: "—", title: "not measured yet (their round trip to the server)" };
  if (mine === undefined) {
    return { text: `${Math.round(theirs / 2)} ms`, title: `their round trip to the server (${theirs} ms) / 2; yours is measured only while you drive a face` };
  }
  return { text: `${Math.round((theirs + mine) / 2)} ms`, title: `(their round trip to the server ${theirs} ms + yours ${mine} ms) / 2: their change to your screen, one way` };
}

function escape(s) {
  return s.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}
