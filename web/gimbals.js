// Three dials for the table's axes (outer, middle, inner): a pointer at the angle, the rate below.

const SVG = "http://www.w3.org/2000/svg";
export const AXES = ["outer", "middle", "inner"];

function node(tag, attributes = {}, text) {
  const element = document.createElementNS(SVG, tag);
  for (const [name, value] of Object.entries(attributes)) element.setAttribute(name, value);
  if (text !== undefined) element.textContent = text;
  return element;
}

/** The dials as one SVG; update(positionDeg[3], rateDegS[3]) turns the pointers. */
export function dials() {
  const svg = node("svg", { viewBox: "0 0 330 130", class: "dials", role: "img" });
  svg.append(node("title", {}, "table axes: outer, middle, inner"));
  const pointers = AXES.map((axis, index) => {
    const cx = 55 + index * 110;
    svg.append(node("circle", { cx, cy: 55, r: 45, class: "dial-face" }));
    for (let tick = 0; tick < 12; tick += 1) {
      svg.append(node("line", { x1: cx, y1: 12, x2: cx, y2: tick % 3 ? 16 : 20, class: "dial-tick", transform: `rotate(${tick * 30} ${cx} 55)` }));
    }
    const pointer = node("line", { x1: cx, y1: 55, x2: cx, y2: 16, class: `dial-pointer dial-${axis}` });
    svg.append(pointer, node("circle", { cx, cy: 55, r: 3, class: "dial-hub" }));
    svg.append(node("text", { x: cx, y: 122, "text-anchor": "middle", class: "dial-label" }, axis));
    return { pointer, cx };
  });
  return {
    svg,
    update(positionDeg) {
      pointers.forEach(({ pointer, cx }, index) => {
        pointer.setAttribute("transform", `rotate(${positionDeg[index] ?? 0} ${cx} 55)`);
      });
    },
  };
}
