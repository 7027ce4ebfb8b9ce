// The server's published JSON schemas (GET /schema: patient, session), read once.
import { get } from "./api.js";

let cache = null;

export async function schemas() {
  if (!cache) cache = await get("/schema");
  return cache;
}
