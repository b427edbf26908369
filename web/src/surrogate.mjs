// A torch-effort surrogate's pose graph (and its model's geometry graph) under onnxruntime-web.
//
// Pose graph (surrogate.export.export_pose_onnx, docs/surrogate-engines.md): inputs `inputs`
// (batch, n_inputs) and `times` (batch, frames); outputs `position` (and `velocity`), either
// (batch, frames, D) for one motion or (batch, K, frames, D) for K hypotheses, and optionally
// `effort`, (batch) or (batch, K): the predicted effort of each. The layout is read from the file's own
// metadata_props (torch_effort.input_names, .coordinates, .training_ranges, .model, ...).
//
// Geometry graph (scripts/web_assets.py export_points_onnx): `position` (batch, frames, D) and, when
// the surrogate varies model parameters, `parameters` (batch, P) -> `points` (batch, frames, n_points,
// dim), with torch_effort.point_names and .point_parents in its metadata.
import { onnxMetadata } from "./onnx-metadata.mjs";

function json(metadata, key, file) {
  if (!(key in metadata)) throw new Error(`${file}: its metadata has no ${key}`);
  try {
    return JSON.parse(metadata[key]);
  } catch (error) {
    throw new Error(`${file}: metadata ${key} is not JSON (${error.message})`);
  }
}

function sameList(a, b) {
  return a.length === b.length && a.every((x, i) => x === b[i]);
}

// A number typed by a person: decimal or exponent notation, finite. Returns {value} or {error}.
export function parseNumber(text) {
  const trimmed = String(text).trim();
  if (trimmed === "") return { error: "empty: expected a number" };
  if (!/^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/.test(trimmed)) {
    return { error: `${JSON.stringify(trimmed)} is not a number` };
  }
  const value = Number(trimmed);
  if (!Number.isFinite(value)) return { error: `${JSON.stringify(trimmed)} is not a finite number` };
  return { value };
}

// A range's bound for a label, rounded inwards to `digits` significant digits (a lower bound up, an
// upper bound down), so that every value the label shows as allowed is accepted.
export function formatBound(value, side, digits = 5) {
  if (value === 0 || !Number.isFinite(value)) return String(value);
  const scale = 10 ** (Math.floor(Math.log10(Math.abs(value))) - digits + 1);
  const units = side === "low" ? Math.ceil(value / scale) : Math.floor(value / scale);
  for (const step of [0, 1, 2]) {
    const text = String(Number(((side === "low" ? units + step : units - step) * scale).toPrecision(digits + 1)));
    if (side === "low" ? Number(text) >= value : Number(text) <= value) return text;
  }
  return String(value);
}

// Shortest text of a number that is still inside [low, high] (the sliders' values are not round).
export function formatNumber(value, low = -Infinity, high = Infinity) {
  for (const digits of [4, 6, 8, 12]) {
    const rounded = Number(value.toPrecision(digits));
    if (rounded >= low && rounded <= high && Math.abs(rounded - value) <= 1e-6 * Math.max(1, Math.abs(value))) {
      return String(rounded);
    }
  }
  return String(value);
}

export class PoseModel {
  // session: an ort.InferenceSession of the pose graph; metadata: its metadata_props; file: its name
  constructor(ort, session, metadata, file) {
    if (metadata["torch_effort.graph"] !== "pose") {
      const kind = metadata["torch_effort.graph"];
      throw new Error(`${file}: not a pose graph (torch_effort.graph is ${kind ? JSON.stringify(kind) : "absent"})`);
    }
    for (const name of ["inputs", "times"]) {
      if (!session.inputNames.includes(name)) throw new Error(`${file}: the graph has no input ${JSON.stringify(name)}`);
    }
    if (!session.outputNames.includes("position")) throw new Error(`${file}: the graph has no output "position"`);
    this.ort = ort;
    this.session = session;
    this.file = file;
    this.metadata = metadata;
    this.model = metadata["torch_effort.model"] || "";
    this.inputNames = json(metadata, "torch_effort.input_names", file);
    this.coordinates = json(metadata, "torch_effort.coordinates", file);
    this.passive = json(metadata, "torch_effort.passive", file);
    this.active = json(metadata, "torch_effort.active", file);
    this.parameters = "torch_effort.parameters" in metadata ? json(metadata, "torch_effort.parameters", file) : [];
    const ranges = json(metadata, "torch_effort.training_ranges", file);
    const n = this.inputNames.length;
    if (!ranges || !Array.isArray(ranges.min) || !Array.isArray(ranges.max) || ranges.min.length !== n || ranges.max.length !== n) {
      throw new Error(`${file}: torch_effort.training_ranges must have min and max with one entry per input (${n})`);
    }
    this.ranges = { min: ranges.min.map(Number), max: ranges.max.map(Number) };
    this.durationIndex = this.inputNames.indexOf("duration");
    if (this.durationIndex < 0) throw new Error(`${file}: no input "duration" among ${this.inputNames.join(", ")}`);
    this.outputs = ["position", "velocity", "effort"].filter((name) => session.outputNames.includes(name));
    const spec = "torch_effort.spec" in metadata ? json(metadata, "torch_effort.spec", file) : {};
    this.modelParameters = spec?.model?.parameters || {};
    this.validation = "torch_effort.validation" in metadata ? json(metadata, "torch_effort.validation", file) : null;
    this.hypotheses = Number(metadata["torch_effort.hypotheses"] || 0) || null; // known after a run otherwise
  }

  // Check named text values against the layout and the training ranges. Returns
  // {inputs: Float32Array, values: number[]} or {errors: [{name, message}]}.
  check(texts) {
    const errors = [];
    const values = this.inputNames.map((name, j) => {
      if (!(name in texts)) {
        errors.push({ name, message: `${name}: missing` });
        return NaN;
      }
      const parsed = parseNumber(texts[name]);
      if (parsed.error) {
        errors.push({ name, message: `${name}: ${parsed.error}` });
        return NaN;
      }
      const low = this.ranges.min[j];
      const high = this.ranges.max[j];
      if (parsed.value < low || parsed.value > high) {
        const range = low === high ? `fixed at ${low} in training` : `the training range is [${low}, ${high}]`;
        errors.push({ name, message: `${name}: ${parsed.value} is outside what the surrogate was trained on (${range})` });
      }
      return parsed.value;
    });
    if (errors.length === 0 && !(values[this.durationIndex] > 0)) {
      errors.push({ name: "duration", message: `duration: expected > 0, got ${values[this.durationIndex]}` });
    }
    if (errors.length) return { errors };
    return { values, inputs: Float32Array.from(values) };
  }

  // One problem (Float32Array of n_inputs) at frame times (Float32Array): {K, F, D, position,
  // velocity, effort, ms} with position/velocity (K * F * D) row-major, effort (K) or null.
  async evaluate(inputs, times) {
    const ort = this.ort;
    const feeds = {
      inputs: new ort.Tensor("float32", inputs, [1, inputs.length]),
      times: new ort.Tensor("float32", times, [1, times.length]),
    };
    const start = performance.now();
    const result = await this.session.run(feeds, this.outputs);
    const ms = performance.now() - start;
    const position = result.position;
    const dims = Array.from(position.dims);
    const D = this.coordinates.length;
    const F = times.length;
    let K;
    if (dims.length === 3 && dims[0] === 1 && dims[1] === F && dims[2] === D) K = 1;
    else if (dims.length === 4 && dims[0] === 1 && dims[2] === F && dims[3] === D) K = dims[1];
    else {
      throw new Error(`${this.file}: output position has shape [${dims}], expected [1, ${F}, ${D}] or [1, K, ${F}, ${D}]`);
    }
    let effort = null;
    if (result.effort) {
      const e = Array.from(result.effort.dims);
      const ok = (e.length === 1 && e[0] === 1 && K === 1) || (e.length === 2 && e[0] === 1 && e[1] === K);
      if (!ok) throw new Error(`${this.file}: output effort has shape [${e}], expected [1] or [1, ${K}]`);
      effort = Float32Array.from(result.effort.data);
    }
    this.hypotheses = K;
    const out = {
      K,
      F,
      D,
      position: Float32Array.from(position.data),
      velocity: result.velocity ? Float32Array.from(result.velocity.data) : null,
      effort,
      ms,
    };
    for (const tensor of Object.values(result)) tensor.dispose?.();
    return out;
  }
}

export class PointsModel {
  constructor(ort, session, metadata, file) {
    if (metadata["torch_effort.graph"] !== "points") {
      throw new Error(`${file}: not a geometry graph (torch_effort.graph is ${JSON.stringify(metadata["torch_effort.graph"])})`);
    }
    this.ort = ort;
    this.session = session;
    this.file = file;
    this.model = metadata["torch_effort.model"] || "";
    this.coordinates = json(metadata, "torch_effort.coordinates", file);
    this.pointNames = json(metadata, "torch_effort.point_names", file);
    this.parents = json(metadata, "torch_effort.point_parents", file);
    this.parameters = json(metadata, "torch_effort.parameters", file);
    this.modelParameters = json(metadata, "torch_effort.model_parameters", file);
    this.dimension = Number(metadata["torch_effort.dimension"] || 2);
    if (this.parents.length !== this.pointNames.length || this.parents.some((p, i) => !(p >= -1 && p < i))) {
      throw new Error(`${file}: torch_effort.point_parents must give each point -1 or an earlier point's index`);
    }
  }

  // Why this geometry does not fit a pose graph (a message), or null when it does.
  mismatch(pose) {
    if (this.model !== pose.model) return `the geometry is of ${this.model}, the surrogate of ${pose.model}`;
    if (!sameList(this.coordinates, pose.coordinates)) {
      return `the geometry's coordinates are ${this.coordinates.join(", ")}, the surrogate's ${pose.coordinates.join(", ")}`;
    }
    for (const p of this.parameters) {
      if (!pose.inputNames.includes(`parameters.${p}`)) return `the geometry needs parameter ${p}, which the surrogate does not take`;
    }
    for (const [name, value] of Object.entries(this.modelParameters)) {
      const other = pose.modelParameters[name];
      if (!this.parameters.includes(name) && other !== undefined && Number(other) !== value) {
        return `parameter ${name} is ${value} in the geometry and ${other} in the surrogate`;
      }
    }
    return null;
  }

  // position (B * F * D) -> {data (B * F * P * dim), dims [B, F, P, dim], ms}; parameters (B * P) or null
  async evaluate(position, B, F, D, parameters = null) {
    const ort = this.ort;
    const feeds = { position: new ort.Tensor("float32", position, [B, F, D]) };
    if (this.session.inputNames.includes("parameters")) {
      feeds.parameters = new ort.Tensor("float32", parameters, [B, this.parameters.length]);
    }
    const start = performance.now();
    const { points } = await this.session.run(feeds);
    const ms = performance.now() - start;
    const out = { data: Float32Array.from(points.data), dims: Array.from(points.dims), ms };
    points.dispose?.();
    return out;
  }
}

// An ort session and the file's metadata from its bytes (Uint8Array).
export async function openGraph(ort, bytes, file, options) {
  const { metadata } = onnxMetadata(bytes); // throws "not an ONNX model (...)" first
  let session;
  try {
    session = await ort.InferenceSession.create(bytes, options);
  } catch (error) {
    throw new Error(`${file}: onnxruntime-web could not load it (${error.message || error})`);
  }
  return { session, metadata };
}
