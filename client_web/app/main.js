// Entry point of the room page: loads the shared face data (mesh, the server's
// expression library, shaders), installs the test hook, and shows the start screen or
// the room the link (#room=...&invite=... or &token=...) names.
import { Api } from "./api.js";
import { loadFace } from "./face.js";
import { facePicker, faces, startScreen } from "./lobby.js";
import { parseLink, usable } from "./link.js";
import { TEXT } from "./messages.js";
import { RoomView } from "./room.js";
import { installTestHook } from "./testhook.js";

const api = new Api("");
const app = document.getElementById("app");
const messageEl = document.getElementById("message");
const statusEl = document.getElementById("status");
let view = null;
let facePromise = null;
let hideTimer = null;

async function libraryJSON() {
  try {
    return (await api.library()).library;
  } catch {
    return null; // an older server: the shipped library
  }
}

const getFace = () => (facePromise ??= libraryJSON().then((lib) => loadFace({ libraryJSON: lib })));

const shown = []; // every message shown, oldest first (the tests read it)

export function showMessage(text, { autoHide = false } = {}) {
  clearTimeout(hideTimer);
  if (text) shown.push(text);
  if (!text) {
    messageEl.hidden = true;
    messageEl.textContent = "";
    return;
  }
  messageEl.textContent = text;
  messageEl.hidden = false;
  if (autoHide) hideTimer = setTimeout(() => showMessage(null), 4000);
}

function onStatus({ state, text, fatal }) {
  statusEl.textContent = text;
  statusEl.dataset.state = state;
  if (fatal) showMessage(text);
  else if (text === TEXT.lost) showMessage(TEXT.lost);
  else if (text === TEXT.reconnected) showMessage(TEXT.reconnected, { autoHide: true });
  else if (state === "open") showMessage(null);
}

function picker(root, done) {
  facePicker(root, api, { onFace: done, onError: (t) => showMessage(t, { autoHide: true }) });
}

async function route() {
  const link = parseLink(location.hash);
  if (view) {
    view.conn.stop();
    clearInterval(view.readoutTimer);
    view = null;
  }
  showMessage(null);
  if (!usable(link)) {
    if (link.room) showMessage(TEXT.badLink);
    startScreen(app, api, {
      onLink: (hash) => { location.hash = hash; },
      onError: (t) => showMessage(t),
    });
    return;
  }
  let face;
  try {
    face = await getFace();
  } catch (e) {
    showMessage(`The face data could not be loaded: ${e.message}`);
    return;
  }
  try {
    view = new RoomView(app, { api, face, link, myFace: faces.chosen(), onStatus, picker });
  } catch (e) {
    showMessage(/WebGL/.test(e.message) ? TEXT.noWebGL : e.message);
    console.error(e);
  }
}

installTestHook(getFace, { view: () => view, TEXT, messages: shown });
window.addEventListener("hashchange", route);
route();
