// Console-side additions to the wire types (console/js/wire.d.ts is generated): fields the
// backend adds additively. Each is optional: the console hides what is absent.
import type { StateMsg } from "./wire";

/** StateMsg.presence: who is here (may be absent on an older server). */
export interface Presence {
  holder: string | null;
  watchers: number;
  clients: number;
}

/** The replay dict inside the state (free-form on the wire). */
export interface ReplayInfo {
  name?: string;
  path?: string;
  position_ns?: number;
  duration_ns?: number;
  speed?: number;
  paused?: boolean;
  finished?: boolean;
  ended?: boolean;
}

/** The state as the console reads it. */
export type State = Omit<StateMsg, "replay"> & { presence?: Presence | null; replay?: ReplayInfo | null };

/** One /ws message (and one item of GET /api/v1/history). */
export interface WsEnvelope {
  type: string;
  data: any;
}
