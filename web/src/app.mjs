// The page: pick a surrogate, set its problem within the training ranges, see the body it predicts
// (three.js, posed by the surrogate's pose graph under onnxruntime-web at the display's frame rate)
// beside a glTF motion file played by three.js's GLTFLoader and AnimationMixer.
//
// What the tests read is on window.effortPage (see the end of this file).
import * as ort from "onnxruntime-web";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { CoordinatePlot } from "./plot.mjs";
import { formatBound, formatNumber, openGraph, PointsModel, PoseModel } from "./surrogate.mjs";
import { Viewport } from "./viewport.mjs";

const MODELS = "models/";
const DENSE_FRAMES = 601; // the motion evaluated once for the trace, the plot and the view's extent
const GROUPS = [
  ["start", "start posture"],
  ["start_velocity", "start velocity"],
  ["end", "target posture"],
  ["end_velocity", "target velocity"],
  ["duration", "duration"],
  ["parameters", "model parameters"],
];

ort.env.wasm.numThreads = 1;
ort.env.wasm.proxy = false;
ort.env.wasm.wasmPaths = new URL("node_modules/onnxruntime-web/dist/", document.baseURI).href;
const SESSION = { executionProviders: ["wasm"], graphOptimizationLevel: "all" };

const $ = (id) => document.getElementById(id);
const formatEffort = (value) => String(Number(value.toPrecision(6)));
const plain = (a) => (a ? Array.from(a) : null);

const state = {
  entries: [], // manifest entries, then surrogates opened from disk
  entry: null,
  pose: null,
  points: null,
  geometryNote: "",
  geometryCache: new Map(), // points file -> PointsModel, reused for another surrogate of the same model
  motion: null,
  selected: 0,
  t: 0,
  playing: false,
  dirty: true,
  running: Promise.resolve(),
  inFlight: false,
  lastPose: null,
  gltf: null,
  motions: [], // glTF files offered: {label, file | bytes, name}
  messages: [],
  errors: [],
  timings: { poseMs: [], pointsMs: [], frames: 0, fps: null, updatesPerSecond: null },
  selecting: 0, // surrogates being loaded
  computed: 0, // motions computed
  refused: 0, // requests refused for their inputs
  failed: 0, // computations that failed (a graph that would not run, or gave a non-finite value)
};

// ---- messages ----------------------------------------------------------------------------------
function showMessages(lines, source) {
  state.messages = lines.map((message) => ({ message, source }));
  for (const m of state.messages) state.errors.push({ ...m, at: performance.now() });
  const box = $("messages");
  box.replaceChildren(...lines.map((line) => Object.assign(document.createElement("div"), { textContent: line })));
  box.hidden = lines.length === 0;
}

function clearMessages(source) {
  if (state.messages.length && state.messages.every((m) => m.source === source || source === undefined)) {
    showMessages([], source);
  }
}

function fail(source, error) {
  showMessages([error instanceof Error ? error.message : String(error)], source);
}

// ---- files ----------------------------------------------------------------------------------------
async function fetchBytes(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  return new Uint8Array(await response.arrayBuffer());
}

async function loadPoints(file, bytes) {
  if (state.geometryCache.has(file)) return state.geometryCache.get(file);
  const { session, metadata } = await openGraph(ort, bytes ?? (await fetchBytes(MODELS + file)), file, SESSION);
  const points = new PointsModel(ort, session, metadata, file);
  state.geometryCache.set(file, points);
  return points;
}

// the geometry for a pose graph: the entry's own, else any loaded or listed one of the same model
async function geometryFor(entry, pose) {
  if (entry.points) {
    const points = await loadPoints(entry.points, entry.pointsBytes);
    const why = points.mismatch(pose);
    if (why) throw new Error(`${entry.points}: does not fit ${pose.file}: ${why}`);
    return { points, note: "" };
  }
  for (const other of state.entries) {
    if (other.points && other !== entry) {
      const points = await loadPoints(other.points, other.pointsBytes);
      if (!points.mismatch(pose)) return { points, note: `geometry of ${pose.model} from ${other.points}` };
    }
  }
  return { points: null, note: `${pose.model || "this model"} has no geometry (points, point_parents): no body to draw: each coordinate is a bead on its own rail (${pose.coordinates.join(", ")}, top to bottom), and plotted below` };
}

// ---- controls ----------------------------------------------------------------------------------
function buildControls(pose, problem) {
  const box = $("controls");
  box.replaceChildren();
  const used = new Set();
  for (const [group, title] of [...GROUPS, ["", "other inputs"]]) {
    const names = pose.inputNames.filter(
      (name) => !used.has(name) && (group === "" || name === group || name.startsWith(`${group}.`)),
    );
    if (!names.length) continue;
    const fieldset = document.createElement("fieldset");
    fieldset.append(Object.assign(document.createElement("legend"), { textContent: title }));
    for (const name of names) {
      used.add(name);
      const j = pose.inputNames.indexOf(name);
      const low = pose.ranges.min[j];
      const high = pose.ranges.max[j];
      const row = document.createElement("div");
      row.className = "control";
      const label = Object.assign(document.createElement("label"), {
        textContent: name.includes(".") && group ? name.slice(group.length + 1) : name,
        title: name,
      });
      const text = Object.assign(document.createElement("input"), { type: "text", inputMode: "decimal", className: "value" });
      text.dataset.name = name;
      text.id = `input-${name.replace(/[^\w-]/g, "_")}`;
      label.htmlFor = text.id;
      text.setAttribute("aria-describedby", `${text.id}-range`);
      const slider = Object.assign(document.createElement("input"), { type: "range", min: "0", max: "1000", step: "1" });
      slider.dataset.name = name;
      slider.disabled = low === high;
      slider.setAttribute("aria-label", `${name} slider`);
      const range = Object.assign(document.createElement("span"), {
        className: "range",
        id: `${text.id}-range`,
        textContent: low === high ? `fixed: ${low}` : `${formatBound(low, "low")} … ${formatBound(high, "high")}`,
      });
      const value = problem && name in problem ? problem[name] : (low + high) / 2;
      text.value = formatNumber(value, low, high);
      slider.value = String(low === high ? 0 : Math.round((1000 * (value - low)) / (high - low)));
      slider.addEventListener("input", () => {
        const v = low + ((high - low) * Number(slider.value)) / 1000;
        text.value = formatNumber(v, low, high);
        requestCompute();
      });
      text.addEventListener("change", () => {
        const v = Number(text.value);
        if (Number.isFinite(v) && high > low) slider.value = String(Math.round((1000 * (v - low)) / (high - low)));
        requestCompute();
      });
      row.append(label, text, slider, range);
      fieldset.append(row);
    }
    box.append(fieldset);
  }
}

function controlTexts() {
  const texts = {};
  for (const input of document.querySelectorAll("#controls input.value")) texts[input.dataset.name] = input.value;
  return texts;
}

// ---- computing the motion ---------------------------------------------------------------------
let computeQueued = false;
function requestCompute() {
  if (computeQueued) return;
  computeQueued = true;
  requestAnimationFrame(() => {
    computeQueued = false;
    compute();
  });
}

// one ort run at a time: runs are chained
function serial(task) {
  const next = state.running.then(task, task);
  state.running = next.catch(() => {});
  return next;
}

function parameterValues(points, values, pose, K) {
  if (!points || !points.parameters.length) return null;
  const row = points.parameters.map((p) => values[pose.inputNames.indexOf(`parameters.${p}`)]);
  const out = new Float32Array(K * row.length);
  for (let k = 0; k < K; k += 1) out.set(row, k * row.length);
  return out;
}

async function compute() {
  const pose = state.pose;
  if (!pose) return null;
  for (const input of document.querySelectorAll("#controls input.value")) input.removeAttribute("aria-invalid");
  const checked = pose.check(controlTexts());
  if (checked.errors) {
    for (const { name } of checked.errors) {
      document.querySelector(`#controls input.value[data-name="${CSS.escape(name)}"]`)?.setAttribute("aria-invalid", "true");
    }
    showMessages(
      [`Refused (the motion shown is unchanged):`, ...checked.errors.map((e) => e.message)],
      "inputs",
    );
    state.refused += 1;
    return null;
  }
  try {
    return await serial(async () => {
      const T = checked.values[pose.durationIndex];
      const times = new Float32Array(DENSE_FRAMES);
      for (let f = 0; f < DENSE_FRAMES; f += 1) times[f] = (T * f) / (DENSE_FRAMES - 1);
      times[DENSE_FRAMES - 1] = T;
      const result = await pose.evaluate(checked.inputs, times);
      for (const [name, values] of [["position", result.position], ["velocity", result.velocity], ["effort", result.effort]]) {
        const bad = values ? values.findIndex((v) => !Number.isFinite(v)) : -1;
        if (bad >= 0) throw new Error(`${pose.file}: the pose graph gave a non-finite ${name} (element ${bad}); nothing drawn`);
      }
      let points = null;
      if (state.points) {
        const params = parameterValues(state.points, checked.values, pose, result.K);
        points = await state.points.evaluate(result.position, result.K, result.F, result.D, params);
      }
      state.motion = { ...result, inputs: checked.inputs, values: checked.values, times, duration: T, points };
      state.selected = Math.min(state.selected, result.K - 1);
      state.computed += 1;
      clearMessages("inputs");
      clearMessages("compute");
      redrawMotion();
      return state.motion;
    });
  } catch (error) {
    state.failed += 1;
    fail("compute", error);
    return null;
  }
}

function redrawMotion() {
  const m = state.motion;
  if (!m) return;
  if (m.points) state.viewport.setBody({ parents: state.points.parents }, m.points, state.selected);
  else state.viewport.setRails(m, state.selected);
  $("no-body").hidden = Boolean(m.points);
  $("no-body").textContent = state.geometryNote;
  state.plot.set({ ...m, coordinates: state.pose.coordinates, selected: state.selected });
  showEffort();
  updateClock();
  state.dirty = true;
}

function showEffort() {
  const m = state.motion;
  const body = $("effort-rows");
  body.replaceChildren();
  if (!m) return;
  for (let k = 0; k < m.K; k += 1) {
    const row = document.createElement("tr");
    row.dataset.hypothesis = String(k);
    row.className = k === state.selected ? "selected" : "";
    const effort = m.effort ? formatEffort(m.effort[k]) : "not predicted";
    row.append(
      Object.assign(document.createElement("td"), { textContent: m.K > 1 ? `${k + 1} of ${m.K}` : "the motion" }),
      Object.assign(document.createElement("td"), { textContent: effort }),
    );
    row.addEventListener("click", () => {
      state.selected = k;
      redrawMotion();
    });
    body.append(row);
  }
  $("effort-note").textContent = m.effort
    ? "predicted by the surrogate's pose graph (its effort output)"
    : `${state.pose.file} has no effort output: this surrogate predicts the motion only`;
}

// ---- the clock ---------------------------------------------------------------------------------
function clockEnd() {
  const surrogate = state.motion ? state.motion.duration : 0;
  const gltf = state.gltf ? state.gltf.duration / state.gltf.timeUnit : 0;
  return Math.max(surrogate, gltf);
}

function speed() {
  const [kind, value] = $("speed").value.split(":");
  const end = clockEnd() || 1;
  return kind === "fit" ? end / Number(value) : Number(value);
}

function updateClock() {
  const end = clockEnd();
  $("scrub").disabled = !(end > 0);
  $("play").disabled = !(end > 0);
  state.t = Math.min(state.t, end);
}

// the view at model time t: the pose graph at [t] (and the geometry), the glTF at t * time_unit
async function poseAt(t) {
  const m = state.motion;
  if (!m || !state.pose) return null;
  const tt = Math.min(Math.max(t, 0), m.duration);
  const times = Float32Array.of(tt);
  const result = await state.pose.evaluate(m.inputs, times);
  let points = null;
  let pointsMs = 0;
  if (state.points) {
    points = await state.points.evaluate(result.position, result.K, 1, result.D, parameterValues(state.points, m.values, state.pose, result.K));
    pointsMs = points.ms;
  }
  const timings = state.timings;
  timings.poseMs.push(result.ms);
  timings.pointsMs.push(pointsMs);
  if (timings.poseMs.length > 600) timings.poseMs.shift(), timings.pointsMs.shift();
  timings.frames += 1;
  if (state.motion !== m) return null; // recomputed meanwhile
  state.lastPose = { time: tt, inputs: m.inputs, times, ...result, points };
  if (!points) state.viewport.updateRails(result.position);
  if (points) {
    const shown = Math.min(DENSE_FRAMES, Math.ceil((tt / m.duration) * (DENSE_FRAMES - 1) - 1e-9));
    state.viewport.updateBody(points, Math.max(shown, 0));
  }
  return state.lastPose;
}

function showGltfAt(t) {
  if (!state.gltf) return;
  state.viewport.setGltfTime(t * state.gltf.timeUnit);
}

function overlayText() {
  const lines = [];
  const end = clockEnd();
  lines.push(`t = ${state.t.toFixed(3)} / ${formatNumber(end)} (model time)`);
  const m = state.motion;
  if (m && state.pose) {
    const which = m.K > 1 ? ` (hypothesis ${state.selected + 1} of ${m.K})` : "";
    const effort = m.effort ? `predicted F = ${formatEffort(m.effort[state.selected])}` : "effort not predicted by this surrogate";
    lines.push(`${state.gltf && state.viewport.body ? "left, " : ""}surrogate ${state.entry?.pose ?? ""}${which}: ${effort}`);
  }
  if (state.gltf) {
    const x = state.gltf.extras || {};
    const where = state.viewport.body ? (state.viewport.layoutMode === "side" ? "right, " : "overlaid, ") : "";
    const effort = Number.isFinite(x.effort_converged) ? `F = ${formatEffort(x.effort_converged)}` : "";
    lines.push(`${where}glTF ${state.gltf.name}${x.model ? `: ${x.model}` : ""} ${x.status ?? ""} ${effort}`.trim());
  }
  return lines.join("\n");
}

async function show(t) {
  state.t = t;
  const end = clockEnd();
  $("scrub").value = String(end > 0 ? Math.round((1000 * t) / end) : 0);
  $("time-readout").textContent = `${t.toFixed(3)} / ${formatNumber(end)}`;
  showGltfAt(t);
  state.plot.draw(t);
  $("overlay").textContent = overlayText();
}

// ---- the glTF motion ------------------------------------------------------------------------------
const loader = new GLTFLoader();

function parseGltf(buffer, name) {
  return new Promise((resolve, reject) => {
    try {
      loader.parse(buffer, "", resolve, (error) => reject(new Error(`${name}: not a readable glTF file (${error.message || error})`)));
    } catch (error) {
      reject(new Error(`${name}: not a readable glTF file (${error.message || error})`));
    }
  });
}

async function setGltf(motion) {
  if (!motion) {
    state.viewport.clearGltf();
    state.gltf = null;
    updateClock();
    state.dirty = true;
    return null;
  }
  try {
    const bytes = motion.bytes ?? (await fetchBytes(MODELS + motion.file));
    const text = motion.name.endsWith(".gltf") ? new TextDecoder().decode(bytes) : null;
    const buffer = text ?? bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
    const gltf = await parseGltf(buffer, motion.name);
    const extras = gltf.asset?.extras || {};
    state.viewport.setGltf(gltf);
    const clip = gltf.animations[0];
    state.gltf = {
      name: motion.name,
      extras,
      duration: clip ? clip.duration : 0,
      timeUnit: Number(extras.time_unit) > 0 ? Number(extras.time_unit) : 1,
      joints: clip ? clip.tracks.filter((t) => t.name.endsWith(".quaternion")).map((t) => t.name.split(".")[0]) : [],
      animated: Boolean(clip),
    };
    clearMessages("gltf");
    $("gltf-info").textContent = gltfInfo(state.gltf, motion.label);
    updateClock();
    state.dirty = true;
    return state.gltf;
  } catch (error) {
    fail("gltf", error);
    $("motion-select").value = "none";
    state.viewport.clearGltf();
    state.gltf = null;
    $("gltf-info").textContent = "";
    updateClock();
    state.dirty = true;
    return null;
  }
}

function gltfInfo(g, label) {
  const x = g.extras;
  const parts = [label || g.name];
  if (x.model) parts.push(`${x.model}, ${x.status}, effort ${formatEffort(Number(x.effort_converged))} (converged rule)`);
  if (x.frames) parts.push(`${x.frames} frames at ${x.fps} per model time unit, t in [${x.time_range}]`);
  if (!g.animated) parts.push("no animation in the file");
  return parts.join(" · ");
}

function offerMotions(entry) {
  state.motions = (entry?.motions || []).map((m) => ({ ...m, name: m.file }));
  refreshMotionSelect(state.motions.length ? 0 : "none");
}

function refreshMotionSelect(pick) {
  const select = $("motion-select");
  select.replaceChildren(Object.assign(document.createElement("option"), { value: "none", textContent: "none" }));
  state.motions.forEach((m, i) => select.append(Object.assign(document.createElement("option"), { value: String(i), textContent: m.label || m.name })));
  select.value = String(pick);
}

// ---- surrogates ----------------------------------------------------------------------------------
async function selectEntry(id) {
  const entry = state.entries.find((e) => e.id === id);
  if (!entry) throw new Error(`no surrogate ${JSON.stringify(id)}`);
  state.playing = false;
  $("play").textContent = "Play";
  state.selecting += 1;
  try {
    const bytes = entry.poseBytes ?? (await fetchBytes(MODELS + entry.pose));
    const { session, metadata } = await openGraph(ort, bytes, entry.pose, SESSION);
    const pose = new PoseModel(ort, session, metadata, entry.pose);
    const { points, note } = await geometryFor(entry, pose);
    // an opened file has no problem of its own: keep the values set now where it takes the same inputs
    const problem = entry.problem ?? currentProblem(pose);
    state.entry = entry;
    state.pose = pose;
    state.points = points;
    state.geometryNote = note;
    state.selected = 0;
    state.motion = null;
    state.t = 0;
    $("surrogate-select").value = id;
    $("model-info").textContent = modelInfo(pose, points, note);
    buildControls(pose, problem);
    clearMessages();
    const computed = await compute();
    if (entry.source === "manifest") {
      offerMotions(entry);
      await setGltf(state.motions[0] || null);
    }
    await show(0);
    await serial(() => poseAt(0));
    state.dirty = true;
    return computed;
  } catch (error) {
    fail("surrogate", error);
    return null;
  } finally {
    state.selecting -= 1;
  }
}

function currentProblem(pose) {
  const texts = controlTexts();
  const out = {};
  pose.inputNames.forEach((name, j) => {
    const value = Number(texts[name]);
    if (name in texts && texts[name].trim() !== "" && value >= pose.ranges.min[j] && value <= pose.ranges.max[j]) out[name] = value;
  });
  return out;
}

function modelInfo(pose, points, note) {
  const v = pose.validation;
  const parts = [
    `${pose.model}: coordinates ${pose.coordinates.join(", ")} (passive ${pose.passive.join(", ") || "none"}; active ${pose.active.join(", ")})`,
    `${pose.inputNames.length} inputs; N_a = ${pose.metadata["torch_effort.N_a"]}, N_p = ${pose.metadata["torch_effort.N_p"]}`,
  ];
  if (v) parts.push(`held-out effort gap median ${formatNumber(v.effort_gap_median)} (validation)`);
  parts.push(points ? `body: points ${points.pointNames.join(" → ")}${note ? ` (${note})` : ""}` : note);
  return parts.join(" · ");
}

function addEntryOption(entry) {
  $("surrogate-select").append(Object.assign(document.createElement("option"), { value: entry.id, textContent: entry.label }));
}

// files from disk: pose graphs, geometry graphs, glTF motions, sorted by what they are
async function openFiles(files) {
  const poses = [];
  const geometry = [];
  for (const file of files) {
    const bytes = new Uint8Array(await file.arrayBuffer());
    const lower = file.name.toLowerCase();
    if (lower.endsWith(".glb") || lower.endsWith(".gltf")) {
      state.motions.push({ label: `${file.name} (opened)`, name: file.name, bytes });
      refreshMotionSelect(state.motions.length - 1);
      await setGltf(state.motions[state.motions.length - 1]);
      continue;
    }
    try {
      const { onnxMetadata } = await import("./onnx-metadata.mjs");
      const kind = onnxMetadata(bytes).metadata["torch_effort.graph"];
      if (kind === "pose") poses.push({ name: file.name, bytes });
      else if (kind === "points") geometry.push({ name: file.name, bytes });
      else throw new Error(`${file.name}: not a torch-effort pose or geometry graph (torch_effort.graph: ${kind ?? "absent"})`);
    } catch (error) {
      fail("surrogate", error.message.startsWith(file.name) ? error : new Error(`${file.name}: ${error.message}`));
      return null;
    }
  }
  for (const g of geometry) state.geometryCache.delete(g.name);
  let last = null;
  for (const p of poses) {
    const id = `file:${p.name}`;
    const entry = {
      id,
      label: `${p.name} (opened)`,
      pose: p.name,
      poseBytes: p.bytes,
      points: geometry[0]?.name ?? null,
      pointsBytes: geometry[0]?.bytes,
      problem: null,
      motions: [],
      source: "file",
    };
    state.entries = state.entries.filter((e) => e.id !== id);
    state.entries.push(entry);
    if (![...$("surrogate-select").options].some((o) => o.value === id)) addEntryOption(entry);
    last = await selectEntry(id);
  }
  if (!poses.length && geometry.length) fail("surrogate", new Error("a geometry graph alone: open it together with a pose graph"));
  return last;
}

// ---- the frame loop ------------------------------------------------------------------------------
let lastFrame = null;
let fpsWindow = { start: null, frames: 0, updates: 0 };

function frame(now) {
  requestAnimationFrame(frame);
  const dt = lastFrame === null ? 0 : Math.min((now - lastFrame) / 1000, 0.25);
  lastFrame = now;
  if (state.playing) {
    const end = clockEnd();
    let t = state.t + dt * speed();
    if (t >= end) {
      if ($("loop").checked) t = 0;
      else {
        t = end;
        pause();
      }
    }
    state.t = t;
    state.dirty = true;
    fpsWindow.frames += 1;
    if (fpsWindow.start === null) fpsWindow.start = now;
    if (now - fpsWindow.start >= 1000) {
      state.timings.fps = (1000 * fpsWindow.frames) / (now - fpsWindow.start);
      state.timings.updatesPerSecond = (1000 * fpsWindow.updates) / (now - fpsWindow.start);
      fpsWindow = { start: now, frames: 0, updates: 0 };
    }
  }
  if (!state.dirty) return;
  show(state.t);
  if (!state.inFlight && state.motion) {
    // the pose graph at this frame's time; a frame that finds a run still going skips it
    state.inFlight = true;
    state.dirty = false;
    serial(() => poseAt(state.t))
      .then(() => {
        fpsWindow.updates += 1;
        state.viewport.render();
      })
      .catch((error) => fail("frame", error))
      .finally(() => {
        state.inFlight = false;
      });
  } else if (!state.motion) {
    state.dirty = false;
    state.viewport.render();
  }
}

function play() {
  if (state.t >= clockEnd()) state.t = 0;
  state.playing = true;
  fpsWindow = { start: null, frames: 0, updates: 0 };
  $("play").textContent = "Pause";
}

function pause() {
  state.playing = false;
  $("play").textContent = "Play";
}

async function seek(t) {
  pause();
  await show(Math.min(Math.max(t, 0), clockEnd()));
  const pose = await serial(() => poseAt(state.t));
  state.viewport.render();
  state.dirty = false;
  return pose;
}

// ---- measurements -------------------------------------------------------------------------------
// one pose evaluation (batch 1, `frames` frames) repeated: milliseconds per run, as the mean of
// each round of `repeats` runs (performance.now() is coarsened to 0.1 ms in a page that is not
// cross-origin isolated, so single runs are not timed one by one); the best and the median round
async function benchmark({ frames = 60, repeats = 200, rounds = 5, warmup = 50 } = {}) {
  const m = state.motion;
  if (!m) throw new Error("benchmark: no motion computed");
  const times = new Float32Array(frames);
  for (let f = 0; f < frames; f += 1) times[f] = (m.duration * f) / Math.max(frames - 1, 1);
  const params = () => parameterValues(state.points, m.values, state.pose, state.pose.hypotheses || 1);
  return serial(async () => {
    for (let i = 0; i < warmup; i += 1) await state.pose.evaluate(m.inputs, times);
    const pose = [];
    const geometry = [];
    let position = null;
    for (let r = 0; r < rounds; r += 1) {
      const start = performance.now();
      for (let i = 0; i < repeats; i += 1) position = await state.pose.evaluate(m.inputs, times);
      pose.push((performance.now() - start) / repeats);
    }
    if (state.points) {
      for (let r = 0; r < rounds; r += 1) {
        const start = performance.now();
        for (let i = 0; i < repeats; i += 1) await state.points.evaluate(position.position, position.K, frames, position.D, params());
        geometry.push((performance.now() - start) / repeats);
      }
    }
    const sorted = (a) => [...a].sort((x, y) => x - y);
    return {
      frames,
      repeats,
      rounds,
      pose_best_ms: sorted(pose)[0],
      pose_median_ms: sorted(pose)[Math.floor(rounds / 2)],
      points_best_ms: geometry.length ? sorted(geometry)[0] : null,
      points_median_ms: geometry.length ? sorted(geometry)[Math.floor(rounds / 2)] : null,
      timer_resolution_ms: timerResolution(),
    };
  });
}

function timerResolution() {
  let smallest = Infinity;
  let last = performance.now();
  for (let i = 0; i < 2000; i += 1) {
    const now = performance.now();
    if (now > last) smallest = Math.min(smallest, now - last);
    last = now;
  }
  return smallest;
}

// the glTF animation's joint angles at times (seconds from its first keyframe); the view is restored
function sampleGltf(seconds) {
  if (!state.gltf) throw new Error("sampleGltf: no glTF motion loaded");
  const out = {};
  for (const s of seconds) {
    state.viewport.setGltfTime(s);
    for (const [name, angle] of Object.entries(state.viewport.gltfAngles())) (out[name] ??= []).push(angle);
  }
  showGltfAt(state.t);
  return out;
}

// ---- start -------------------------------------------------------------------------------------------
async function start() {
  state.viewport = new Viewport($("view"));
  state.plot = new CoordinatePlot($("plot"));
  $("surrogate-select").addEventListener("change", (e) => selectEntry(e.target.value));
  $("compute").addEventListener("click", () => compute());
  $("play").addEventListener("click", () => (state.playing ? pause() : play()));
  $("scrub").addEventListener("input", (e) => {
    pause();
    state.t = (clockEnd() * Number(e.target.value)) / 1000;
    state.dirty = true;
  });
  $("layout").addEventListener("change", (e) => {
    state.viewport.setLayout(e.target.value);
    state.dirty = true;
  });
  $("motion-select").addEventListener("change", (e) => setGltf(e.target.value === "none" ? null : state.motions[Number(e.target.value)]));
  $("open-motion").addEventListener("change", (e) => openFiles([...e.target.files]));
  $("open-surrogate").addEventListener("change", (e) => openFiles([...e.target.files]));
  const view = $("view-box");
  view.addEventListener("dragover", (e) => e.preventDefault());
  view.addEventListener("drop", (e) => {
    e.preventDefault();
    openFiles([...e.dataTransfer.files]);
  });
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
    if (e.code === "Space") {
      e.preventDefault();
      state.playing ? pause() : play();
    } else if (e.code === "ArrowRight" || e.code === "ArrowLeft") {
      pause();
      const step = clockEnd() / 600;
      state.t = Math.min(Math.max(state.t + (e.code === "ArrowRight" ? step : -step), 0), clockEnd());
      state.dirty = true;
    }
  });
  requestAnimationFrame(frame);
  try {
    const manifest = await (await fetch(`${MODELS}index.json`)).json();
    if (manifest.format !== "torch-effort-web-models") throw new Error(`${MODELS}index.json: not a torch-effort-web-models manifest`);
    state.entries = manifest.surrogates.map((e) => ({ ...e, source: "manifest" }));
    for (const entry of state.entries) addEntryOption(entry);
    if (state.entries.length) await selectEntry(state.entries[0].id);
  } catch (error) {
    fail("manifest", error);
  }
  page.ready = true;
}

// ---- what the tests (and a console) read ------------------------------------------------------------
const page = {
  ready: false,
  get entry() {
    return state.entry?.id ?? null;
  },
  get layout() {
    const p = state.pose;
    if (!p) return null;
    return { file: p.file, model: p.model, inputNames: p.inputNames, coordinates: p.coordinates, ranges: p.ranges, hypotheses: p.hypotheses, metadata: p.metadata };
  },
  get geometry() {
    const g = state.points;
    return g ? { file: g.file, pointNames: g.pointNames, parents: g.parents, dimension: g.dimension } : null;
  },
  get geometryNote() {
    return state.geometryNote;
  },
  get motion() {
    const m = state.motion;
    if (!m) return null;
    return {
      inputs: plain(m.inputs),
      values: m.values,
      times: plain(m.times),
      dims: [m.K, m.F, m.D],
      position: plain(m.position),
      velocity: plain(m.velocity),
      effort: plain(m.effort),
      points: m.points ? { dims: m.points.dims, data: plain(m.points.data) } : null,
      ms: m.ms,
    };
  },
  get lastPose() {
    const p = state.lastPose;
    if (!p) return null;
    return {
      time: p.time,
      inputs: plain(p.inputs),
      times: plain(p.times),
      dims: [p.K, p.F, p.D],
      position: plain(p.position),
      velocity: plain(p.velocity),
      effort: plain(p.effort),
      points: p.points ? { dims: p.points.dims, data: plain(p.points.data) } : null,
      ms: p.ms,
    };
  },
  get gltf() {
    const g = state.gltf;
    return g ? { name: g.name, extras: g.extras, duration: g.duration, joints: g.joints, timeUnit: g.timeUnit } : null;
  },
  get messages() {
    return state.messages.map((m) => m.message);
  },
  get errors() {
    return state.errors.map(({ message, source }) => ({ message, source }));
  },
  get timings() {
    const t = state.timings;
    const median = (a) => (a.length ? [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)] : null);
    return { frames: t.frames, poseMedianMs: median(t.poseMs), pointsMedianMs: median(t.pointsMs), fps: t.fps, updatesPerSecond: t.updatesPerSecond };
  },
  get computed() {
    return state.computed;
  },
  get refused() {
    return state.refused;
  },
  get failed() {
    return state.failed;
  },
  get time() {
    return state.t;
  },
  get playing() {
    return state.playing;
  },
  get busy() {
    return state.selecting > 0 || state.inFlight || computeQueued;
  },
  select: (id) => selectEntry(id),
  compute: () => compute(),
  seek,
  play,
  pause,
  benchmark,
  sampleGltf,
  selectHypothesis(k) {
    state.selected = k;
    redrawMotion();
  },
  settle: () => serial(() => null),
};
window.effortPage = page;
start();
