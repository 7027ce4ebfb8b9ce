// The live page's account of a stop and the way back (screens/live.js): what stopped the
// session, in words, with its joint and its session time; what the loop does with the leg;
// and what the therapist can do next (Acknowledge once the stop has released, then Start
// again or End), with the loop's reason whenever it cannot be done yet.
import { h } from "../dom.js";
import { stopSentence, stopStateWords } from "../format.js";

const LATCHED = ["faulted", "estopped"];

/** The panel; ``update(view)`` redraws it from the session's snapshot and the page's own
 * knowledge: { state, fault, fault_joint, fault_t, stop_phase, torque_on, refusals, message,
 * ended, endStatus, reloaded, acknowledged, relayedFrom, origin, legNow }; ``relayedFrom``: the
 * station that runs it when it is another one (its controls are there, so the way back is
 * said there); ``origin``: the Start's loop time, which the stop's time is counted from (as
 * on the report); ``legNow``: what the stop does with the leg now, in the words the E-STOP
 * button says too (stopStateWords of the page's newest samples), else the snapshot's. */
export function recoveryPanel() {
  const what = h("p", { id: "stop-what", class: "stop-what" });
  const leg = h("p", { id: "stop-leg" });
  const next = h("p", { id: "stop-next", class: "hint" });
  const element = h("section", { id: "stop-panel", class: "card stop-panel", "aria-labelledby": "stop-panel-h", role: "status", hidden: true },
    h("h2", { id: "stop-panel-h" }, "What happened"), what, leg, next);
  // The last stop said, kept after an acknowledgement (the snapshot then has no fault).
  let lastStop = "";
  const update = (v) => {
    const latched = LATCHED.includes(v.state);
    const there = v.relayedFrom ? ` on station ${v.relayedFrom}` : "";
    if (latched && v.fault && v.fault !== "none") {
      const t = v.fault_t === null || v.fault_t === undefined ? v.fault_t : v.fault_t - (v.origin ?? 0);
      lastStop = stopSentence(v.fault, v.fault_joint, t, v.reloaded && v.fault === "heartbeat");
    }
    element.hidden = !lastStop && !v.ended;
    what.textContent = lastStop;
    if (v.ended) {
      leg.textContent = `The session has ended (${v.endStatus || v.state}); its loop has exited and the torque is off.`;
      next.textContent = "Its recording is kept: open the Summary.";
      return;
    }
    if (latched) {
      leg.textContent = v.legNow || stopStateWords(v.stop_phase, v.torque_on).panel;
      const why = (v.refusals || {}).acknowledge;
      next.textContent = why
        ? `Acknowledge is not possible yet: ${why}.`
        : `Acknowledge the stop${there}, then Start again (the routine starts from its beginning) or End the session.`;
      return;
    }
    if (v.state === "idle" && lastStop) {
      leg.textContent = "Acknowledged: the torque is off and the leg is free.";
      next.textContent = `Start again${there} (the routine starts from its beginning) or End the session.`;
      return;
    }
    leg.textContent = "";
    next.textContent = lastStop ? "Started again after it." : "";
  };
  return { element, update };
}
