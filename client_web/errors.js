// The protocol's errors, split by blame, and the websocket close codes they carry
// (mirrors protocol/mien_protocol/errors.py; SPEC.md "Close codes").
//
//   ProtocolError            base; .code: a CloseCode number, .message
//   ├── RemoteProtocolError  the peer sent bytes or text we cannot accept (4400)
//   └── LocalProtocolError   we were asked to encode something invalid (1011)

export const CloseCode = Object.freeze({
  NORMAL: 1000,
  GOING_AWAY: 1001,
  POLICY_VIOLATION: 1008,
  MESSAGE_TOO_BIG: 1009,
  INTERNAL_ERROR: 1011,
  SERVICE_RESTART: 1012,
  TRY_AGAIN_LATER: 1013,
  BAD_TOKEN: 4001,
  TOKEN_EXPIRED: 4002,
  ROOM_FULL: 4003,
  UNKNOWN_ROOM: 4004,
  UNKNOWN_AVATAR: 4005,
  SLOW_CONSUMER: 4007,
  RATE_LIMITED: 4008,
  AVATAR_DELETED: 4404,
  PROTOCOL_ERROR: 4400,
  VERSION_UNSUPPORTED: 4426,
});

export class ProtocolError extends Error {
  constructor(message, code) {
    super(message);
    this.name = new.target.name;
    this.code = code ?? new.target.defaultCode;
  }
}
ProtocolError.defaultCode = CloseCode.PROTOCOL_ERROR;

export class RemoteProtocolError extends ProtocolError {}
RemoteProtocolError.defaultCode = CloseCode.PROTOCOL_ERROR;

export class LocalProtocolError extends ProtocolError {}
LocalProtocolError.defaultCode = CloseCode.INTERNAL_ERROR;
