// The charts' data, apart from their drawing (charts.js, uPlot): the live charts' rolling
// buffers, the replay's overlay, the progress series. Pure (no DOM, no uPlot), so that they
// can be tested on their own (web/tests/chart-data.test.js).

/** A chart's size for its container's width (at least 280 px wide). */
export function chartSize(clientWidth, fallback = 560, height = 150) {
  return { width: Math.max(280, Math.floor((clientWidth || fallback) - 8)), height };
}

/** One leg's live buffer: time, per joint measured and desired angle, tracking error and
 * torque, and each sample's loop clock (wall). */
export function legBuffer(joints) {
  return { t: [], q: joints.map(() => []), qr: joints.map(() => []), err: joints.map(() => []), tau: joints.map(() => []), wall: [] };
}

/** Append a samples message (rows of per-joint values) to a leg's buffer. The tracking
 * error is desired minus measured, none where either is missing. */
export function appendSamples(b, msg, nJoints) {
  for (let k = 0; k < msg.t.length; k++) {
    b.t.push(msg.t[k]);
    b.wall.push(msg.wall ? msg.wall[k] : null);
    for (let i = 0; i < nJoints; i++) {
      const q = msg.q_deg[k][i];
      const qr = msg.q_ref_deg[k][i];
      b.q[i].push(q); b.qr[i].push(qr); b.err[i].push(q === null || qr === null ? null : qr - q);
      b.tau[i].push(msg.tau[k][i]);
    }
  }
}

/** Drop a buffer's samples older than ``windowS`` before its newest, and any beyond
 * ``maxPoints``; the number dropped. */
export function trimBuffer(b, windowS, maxPoints) {
  const t1 = b.t.at(-1);
  let cut = 0;
  while (cut < b.t.length && (b.t[cut] < t1 - windowS || b.t.length - cut > maxPoints)) cut++;
  if (cut) {
    b.t.splice(0, cut); b.wall.splice(0, cut);
    for (const arr of [b.q, b.qr, b.err, b.tau]) arr.forEach((a) => a.splice(0, cut));
  }
  return cut;
}

/** The legs' buffers cut to the samples every leg has (they arrive leg by leg, with the
 * same periods: the decimation picks by period index); null while a leg has none. */
export function alignLegs(bufs) {
  if (bufs.some((b) => !b.t.length)) return null;
  const tEnd = Math.min(...bufs.map((b) => b.t.at(-1)));
  const ends = bufs.map((b) => { let e = b.t.length - 1; while (e > 0 && b.t[e] > tEnd) e--; return e + 1; });
  const n = Math.min(...ends);
  return bufs.map((b, k) => {
    const a = ends[k] - n;
    const cut = (arr) => arr.slice(a, ends[k]);
    return { t: cut(b.t), wall: b.wall[ends[k] - 1], q: b.q.map(cut), qr: b.qr.map(cut), err: b.err.map(cut), tau: b.tau.map(cut) };
  });
}

/** Joint ``i``'s column of a recorded leg's channel: rows of per-joint values, or one
 * array per joint. */
export function columns(legData, key, i) {
  const rows = legData[key];
  if (!rows) return [];
  return Array.isArray(rows[0]) ? rows.map((r) => r[i]) : (rows[i] || []);
}

/** Another session's values resampled onto this one's times (the nearest earlier sample;
 * none after the other session's end). */
export function overlayNearest(t, otherT, otherValues) {
  let k = 0;
  return t.map((tt) => { while (k < otherT.length - 1 && otherT[k + 1] <= tt) k++; return tt <= otherT.at(-1) ? otherValues[k] : null; });
}

/** The progress chart's series, one point per session: mean tracking RMS over the joints,
 * length in minutes, pain and comfort (null where a session has none). */
export function progressSeries(items) {
  const mean = (s, key) => {
    const v = Object.values(s.joints || {}).map((j) => j[key]).filter((y) => y !== null && y !== undefined);
    return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
  };
  return {
    x: items.map((_, i) => i + 1),
    rms: items.map((s) => mean(s, "tracking_rmse_deg")),
    minutes: items.map((s) => (s.duration_s ? s.duration_s / 60 : null)),
    pain: items.map((s) => s.pain_score ?? null),
    comfort: items.map((s) => s.comfort_score ?? null),
  };
}

/** Radians to degrees, none kept as none. */
export const deg = (rad) => (rad === null || rad === undefined ? null : (rad * 180) / Math.PI);

/** The joints the sessions report, and the legs (sorted) of which one reports a ROM reached. */
export function romJointsAndLegs(items) {
  const joints = [];
  const legs = [];
  for (const s of items) {
    for (const j of Object.values(s.joints || {})) {
      if (!joints.includes(j.joint)) joints.push(j.joint);
      if (j.rom_reached_rad && !legs.includes(j.leg)) legs.push(j.leg);
    }
  }
  legs.sort();
  return { joints, legs };
}
