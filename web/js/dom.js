// Small DOM helpers shared by the page's modules.

/** `el("td", {text: "x", class: "num"}, child...)`: an element with attributes, text and children. */
export function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  e.append(...kids);
  return e;
}
