// Dotted field paths ("profile.rom.knee.min_deg") into nested documents. Pure.

/** Set ``value`` at the dotted ``path`` of ``doc``, making the objects on the way. */
export function setPath(doc, path, value) {
  const parts = path.split(".");
  let node = doc;
  for (const p of parts.slice(0, -1)) node = node[p] = node[p] || {};
  node[parts.at(-1)] = value;
  return doc;
}

/** The value at the dotted ``path`` of ``doc`` (undefined where a part is missing). */
export function getPath(doc, path) {
  let node = doc;
  for (const p of path.split(".")) {
    if (node === null || node === undefined) return undefined;
    node = node[p];
  }
  return node;
}
