// The coordinates against time (2D canvas): every coordinate of the selected hypothesis in its own
// colour (the others faint), a cursor at the current time. Drawn for every model, with or without
// geometry (toy 2 has none: this is then its only picture).
export const COLOURS = ["#1f4e79", "#c0392b", "#27ae60", "#8e44ad", "#d35400", "#16a085", "#7f8c8d"];

export class CoordinatePlot {
  constructor(canvas) {
    this.canvas = canvas;
    this.motion = null;
    new ResizeObserver(() => this.draw(this.time ?? 0)).observe(canvas);
  }

  // motion: {times (F), position (K * F * D), K, F, D, coordinates, selected}
  set(motion) {
    this.motion = motion;
    let low = Infinity;
    let high = -Infinity;
    for (const v of motion.position) {
      low = Math.min(low, v);
      high = Math.max(high, v);
    }
    const pad = 0.06 * Math.max(high - low, 1e-9);
    this.range = [low - pad, high + pad];
  }

  clear() {
    this.motion = null;
    this.draw(0);
  }

  draw(time) {
    this.time = time;
    const canvas = this.canvas;
    const ratio = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(canvas.clientWidth * ratio));
    const height = Math.max(1, Math.round(canvas.clientHeight * ratio));
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    const g = canvas.getContext("2d");
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    g.clearRect(0, 0, w, h);
    g.fillStyle = "#ffffff";
    g.fillRect(0, 0, w, h);
    const m = this.motion;
    if (!m) return;
    const left = 48;
    const right = w - 12;
    const top = 10;
    const bottom = h - 22;
    const T = m.times[m.times.length - 1] || 1;
    const [low, high] = this.range;
    const x = (t) => left + ((right - left) * t) / T;
    const y = (v) => bottom - ((bottom - top) * (v - low)) / (high - low);
    g.strokeStyle = "#cccccc";
    g.lineWidth = 1;
    g.strokeRect(left, top, right - left, bottom - top);
    g.fillStyle = "#444444";
    g.font = "11px system-ui, sans-serif";
    g.textAlign = "right";
    g.fillText(low.toPrecision(3), left - 4, bottom);
    g.fillText(high.toPrecision(3), left - 4, top + 9);
    g.textAlign = "center";
    g.fillText("0", left, h - 6);
    g.textAlign = "right";
    g.fillText(`t = ${Number(T.toPrecision(6))}`, right, h - 6);
    if (low < 0 && high > 0) {
      g.strokeStyle = "#e5e5e5";
      g.beginPath();
      g.moveTo(left, y(0));
      g.lineTo(right, y(0));
      g.stroke();
    }
    const order = [...Array(m.K).keys()].sort((a, b) => (a === m.selected) - (b === m.selected));
    for (const k of order) {
      for (let d = 0; d < m.D; d += 1) {
        g.strokeStyle = COLOURS[d % COLOURS.length];
        g.globalAlpha = k === m.selected ? 1 : 0.25;
        g.lineWidth = k === m.selected ? 2 : 1;
        g.beginPath();
        for (let f = 0; f < m.F; f += 1) {
          const px = x(m.times[f]);
          const py = y(m.position[(k * m.F + f) * m.D + d]);
          if (f === 0) g.moveTo(px, py);
          else g.lineTo(px, py);
        }
        g.stroke();
      }
    }
    g.globalAlpha = 1;
    g.textAlign = "left";
    m.coordinates.forEach((name, d) => {
      g.fillStyle = COLOURS[d % COLOURS.length];
      g.fillText(name, left + 8 + 60 * d, top + 14);
    });
    g.strokeStyle = "#e67e22";
    g.lineWidth = 1.5;
    g.beginPath();
    g.moveTo(x(Math.min(time, T)), top);
    g.lineTo(x(Math.min(time, T)), bottom);
    g.stroke();
  }
}
