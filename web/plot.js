// A small SVG plotter: one panel of points-and-lines series against their index.

const SVG = "http://www.w3.org/2000/svg";
const MARGIN = { left: 62, right: 12, top: 26, bottom: 42 };

function node(tag, attributes = {}, text) {
  const element = document.createElementNS(SVG, tag);
  for (const [name, value] of Object.entries(attributes)) element.setAttribute(name, value);
  if (text !== undefined) element.textContent = text;
  return element;
}

/** About count round tick values covering [low, high] (steps of 1, 2 or 5 times 10^n). */
export function ticks(low, high, count = 5) {
  const span = high - low || Math.abs(high) || 1;
  const raw = span / count;
  const power = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * power).find((s) => s >= raw);
  const values = [];
  for (let v = Math.ceil(low / step) * step; v <= high + step * 1e-9; v += step) {
    values.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  }
  return values;
}

function label(value) {
  const size = Math.abs(value);
  return size !== 0 && (size >= 1e5 || size < 1e-3) ? value.toExponential(1) : String(+value.toPrecision(4));
}

/**
 * An SVG panel: series = [{name, values, className}] drawn against the index 1..n.
 * title, xLabel and yLabel (with its unit) are written on the panel; a legend names the series.
 */
export function panel({ title, xLabel, yLabel, series, width = 420, height = 260 }) {
  const svg = node("svg", { viewBox: `0 0 ${width} ${height}`, class: "plot", role: "img" });
  svg.append(node("title", {}, `${title}: ${yLabel} against ${xLabel}`));
  const all = series.flatMap((s) => s.values).filter(Number.isFinite);
  const count = Math.max(1, ...series.map((s) => s.values.length));
  const yTicks = ticks(Math.min(0, ...all), Math.max(0, ...all));
  const yLow = Math.min(yTicks[0], ...all);
  const yHigh = Math.max(yTicks[yTicks.length - 1], ...all);
  const plotWidth = width - MARGIN.left - MARGIN.right;
  const plotHeight = height - MARGIN.top - MARGIN.bottom;
  const x = (index) => MARGIN.left + (count === 1 ? plotWidth / 2 : (index * plotWidth) / (count - 1));
  const y = (value) => MARGIN.top + ((yHigh - value) / (yHigh - yLow || 1)) * plotHeight;

  svg.append(node("text", { x: width / 2, y: 16, class: "plot-title", "text-anchor": "middle" }, title));
  svg.append(node("rect", { x: MARGIN.left, y: MARGIN.top, width: plotWidth, height: plotHeight, class: "plot-frame" }));
  for (const value of yTicks) {
    svg.append(node("line", { x1: MARGIN.left, x2: MARGIN.left + plotWidth, y1: y(value), y2: y(value), class: value === 0 ? "plot-zero" : "plot-grid" }));
    svg.append(node("text", { x: MARGIN.left - 4, y: y(value) + 4, class: "plot-tick", "text-anchor": "end" }, label(value)));
  }
  for (const value of ticks(1, count, 6).filter((v) => Number.isInteger(v))) {
    svg.append(node("text", { x: x(value - 1), y: MARGIN.top + plotHeight + 14, class: "plot-tick", "text-anchor": "middle" }, String(value)));
  }
  svg.append(node("text", { x: MARGIN.left + plotWidth / 2, y: height - 6, class: "plot-axis", "text-anchor": "middle" }, xLabel));
  const yMiddle = MARGIN.top + plotHeight / 2;
  svg.append(node("text", { x: 12, y: yMiddle, class: "plot-axis", "text-anchor": "middle", transform: `rotate(-90 12 ${yMiddle})` }, yLabel));

  series.forEach((s, order) => {
    const group = node("g", { class: `series ${s.className}`, "data-series": s.name });
    const points = s.values.map((v, i) => `${x(i).toFixed(1)},${y(v).toFixed(1)}`).join(" ");
    group.append(node("polyline", { points, class: "series-line" }));
    s.values.forEach((v, i) => group.append(node("circle", { cx: x(i), cy: y(v), r: 2.5, class: "series-point" })));
    svg.append(group);
    const legendX = MARGIN.left + plotWidth - 70;
    const legendY = MARGIN.top + 12 + order * 14;
    svg.append(node("line", { x1: legendX, x2: legendX + 14, y1: legendY - 4, y2: legendY - 4, class: `legend-mark ${s.className}` }));
    svg.append(node("text", { x: legendX + 18, y: legendY, class: "plot-legend" }, s.name));
  });
  return svg;
}
