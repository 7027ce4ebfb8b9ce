// A session's number among its patient's sessions ("Session 3"), the name every screen
// gives it (the database id is for URLs only): the server numbers them on the patient's
// progress (GET /patients/{id}/progress, ``number``), as the patient page and its charts do.
import { get } from "../api.js";

/** The numbers of a patient's sessions by session id (empty when the server cannot say). */
export async function sessionNumbersOf(patientId) {
  try {
    const progress = await get(`/patients/${patientId}/progress`);
    return new Map((progress.sessions || []).map((s, i) => [s.session_id, s.number ?? i + 1]));
  } catch {
    return new Map();
  }
}
