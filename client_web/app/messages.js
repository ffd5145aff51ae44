// Every message the room page shows a person, in one place (the browser tests assert
// these exact texts), and the mapping from websocket close codes and REST error codes.
import { CloseCode } from "../errors.js";

export const TEXT = Object.freeze({
  badLink: "This room link is not valid. Ask the person who invited you for a new link.",
  expired: "This room link has expired. Ask the person who invited you for a new link.",
  unknownRoom: "This room does not exist. Check the link.",
  roomFull: "This room is full. Try again later.",
  lost: "Connection lost. Reconnecting…",
  reconnected: "Reconnected.",
  unknownAvatar: "Your avatar is no longer on the server. Pick or create another one.",
  avatarDeleted: "Your avatar was deleted. Pick or create another one.",
  takenOver: "Your avatar was taken over by another window.",
  version: "This page is out of date. Reload it.",
  noWebGL: "This browser has no WebGL 2: the faces cannot be drawn.",
  connecting: "Connecting…",
  connected: "Connected.",
});

/** Close codes after which reconnecting cannot help: -> the text to show. */
const FATAL = {
  [CloseCode.BAD_TOKEN]: TEXT.badLink,
  [CloseCode.TOKEN_EXPIRED]: TEXT.expired,
  [CloseCode.ROOM_FULL]: TEXT.roomFull,
  [CloseCode.UNKNOWN_ROOM]: TEXT.unknownRoom,
  [CloseCode.UNKNOWN_AVATAR]: TEXT.unknownAvatar,
  [CloseCode.AVATAR_DELETED]: TEXT.avatarDeleted,
  [CloseCode.VERSION_UNSUPPORTED]: TEXT.version,
};

/** -> {fatal: bool, text}: what a websocket close means for the person. 1008 after a
 * newer connection claimed our avatar is fatal too (reconnecting would steal it back). */
export function closeMeaning(code, reason = "") {
  if (code in FATAL) return { fatal: true, text: FATAL[code] };
  if (code === CloseCode.POLICY_VIOLATION && /taken over/.test(reason)) {
    return { fatal: true, text: TEXT.takenOver };
  }
  return { fatal: false, text: TEXT.lost };
}

/** REST error of the join-token call -> the text to show. */
export function tokenErrorText(status, code) {
  if (status === 404 && code !== "not_found_avatar") return TEXT.unknownRoom;
  if (code === "invite_expired" || code === "expired") return TEXT.expired;
  if (code === "not_owner") return TEXT.unknownAvatar;
  return TEXT.badLink;
}
