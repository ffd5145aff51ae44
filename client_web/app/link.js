// Room links: "/#room=<id>&invite=<invite token>" (what the server's invite_url is) or
// "/#room=<id>&token=<join token>". Parsing never throws; a link that names no room is
// {room: null}.

/** location.hash (or a whole URL) -> {room, invite, token}. */
export function parseLink(text) {
  const s = String(text ?? "");
  const i = s.indexOf("#");
  const hash = i >= 0 ? s.slice(i + 1) : s;
  const p = new URLSearchParams(hash);
  const val = (k) => (p.get(k) || "").trim() || null;
  return { room: val("room"), invite: val("invite"), token: val("token") };
}

/** {room, invite?, token?} -> "#room=...&invite=..." */
export function formatLink({ room, invite = null, token = null }) {
  const p = new URLSearchParams({ room });
  if (invite) p.set("invite", invite);
  if (token) p.set("token", token);
  return `#${p.toString()}`;
}

/** True when the link can get us into a room (a room id and a credential). */
export const usable = (link) => Boolean(link.room && (link.invite || link.token));
