// Entry point of the room page: loads the shared face data, installs the test hook, and
// starts the lobby or the room the link names.
import { loadFace } from "./face.js";
import { installTestHook } from "./testhook.js";

let facePromise = null;
const getFace = () => (facePromise ??= loadFace());

installTestHook(getFace);
