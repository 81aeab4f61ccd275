// starfx tune: the page. Every change asks the server for a new preview; the latest wins.
"use strict";

const token = document.querySelector('meta[name="starfx-token"]').content;
const $ = (selector) => document.querySelector(selector);
const tune = {
  state: null, // the server's /api/state
  pair: null, // the pair shown
  params: {}, // node -> param -> value, over the pipeline's
  lights: [], // light edits: {x, y, star, scale, radius_px}, in image pixels
  preview: null, // the last preview shown
  picked: null, // {x, y, record, kind} of the light clicked, in image pixels
  before: null, // the pair's photo without stars, at the preview's size
  previews: 0, // how many previews were shown (tests wait on it)
  drafts: {}, // pair -> {params, lights}: edits not saved yet, kept while other pairs show
};
window.starfxTune = tune;

async function api(path, body) {
  const response = await fetch(path, {
    method: body === undefined ? "GET" : "POST",
    headers: { "X-Starfx-Token": token, "Content-Type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const answer = await response.json();
  if (!response.ok) throw new Error(answer.error || response.statusText);
  return answer;
}

function say(text, error = false) {
  const status = $("#status");
  status.textContent = text;
  status.classList.toggle("error", error);
}

// Previews: one request at a time; a change made meanwhile asks again when it returns.
let inFlight = false;
let again = false;
function refresh() {
  if (inFlight) {
    again = true;
    return;
  }
  inFlight = true;
  again = false;
  const asked = performance.now();
  api("/api/preview", { pair: tune.pair, params: tune.params, lights: tune.lights })
    .then((preview) => {
      if (again) return;
      show(preview, performance.now() - asked);
    })
    .catch((error) => say(error.message, true))
    .finally(() => {
      inFlight = false;
      if (again) refresh();
    });
}

function show(preview, milliseconds) {
  tune.preview = preview;
  const image = $("#preview");
  image.onload = () => {
    tune.previews += 1;
    document.body.dataset.previews = String(tune.previews);
  };
  image.src = $("#show-before").checked && tune.before ? tune.before : preview.image;
  $("#overlay").setAttribute("viewBox", `0 0 ${preview.width} ${preview.height}`);
  drawLights();
  const computed = preview.computed.length ? preview.computed.join(", ") : "nothing (memory)";
  const warned = preview.warnings.length ? ` · ${preview.warnings.join("; ")}` : "";
  say(`${tune.pair}: preview in ${Math.round(milliseconds)} ms · computed: ${computed}${warned}`);
  if (tune.picked) pick(tune.picked.x, tune.picked.y, 1); // the same light in the new records
}

function svg(tag, attributes) {
  const element = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [name, value] of Object.entries(attributes)) element.setAttribute(name, value);
  return element;
}

function drawLights() {
  const overlay = $("#overlay");
  overlay.replaceChildren();
  const preview = tune.preview;
  if (!preview) return;
  const s = preview.scale;
  if ($("#show-rejected").checked) {
    for (const region of preview.rejected) {
      overlay.append(svg("circle", { cx: region.x * s, cy: region.y * s, r: 2, class: "region" }));
    }
  }
  if (!$("#show-lights").checked) return;
  for (const light of preview.lights) {
    const star = light.luminance > 0;
    const classes = [star ? "star" : "none"];
    if (light.by_hand || light.hand_scale) classes.push("hand");
    if (tune.picked && tune.picked.record === light) classes.push("picked");
    const r = Math.max(6, light.radius_px * s + 4);
    overlay.append(svg("circle", { cx: light.x * s, cy: light.y * s, r, class: classes.join(" ") }));
  }
}

// Clicking: the nearest light or rejected region within 14 screen px, else a point to add.
function imagePoint(event) {
  const image = $("#preview");
  const box = image.getBoundingClientRect();
  const perScreenPx = tune.preview.width / box.width / tune.preview.scale;
  return {
    x: (event.clientX - box.left) * perScreenPx,
    y: (event.clientY - box.top) * perScreenPx,
    reach: 14 * perScreenPx,
  };
}

function nearest(x, y, reach) {
  let found = null;
  let best = Infinity;
  const consider = (record, kind) => {
    const distance = Math.hypot(record.x - x, record.y - y);
    const radius = (record.radius_px || 0) + reach;
    if (distance <= radius && distance < best) {
      best = distance;
      found = { record, kind };
    }
  };
  tune.preview.lights.forEach((record) => consider(record, "light"));
  tune.preview.rejected.forEach((record) => consider(record, "region"));
  return found;
}

function pick(x, y, reach) {
  const found = nearest(x, y, reach);
  tune.picked = found ? { x: found.record.x, y: found.record.y, ...found } : { x, y };
  showPicked();
  drawLights();
}

const SHOWN = [
  ["color_class", "class"],
  ["hue_deg", "hue °"],
  ["saturation", "saturation"],
  ["disparity_used", "disparity px"],
  ["depth_source", "depth from"],
  ["luminance", "luminance V_S"],
  ["rejected", "rejected"],
  ["reason", "rejected"],
  ["by_hand", "by hand"],
  ["hand_scale", "scale by hand"],
  ["radius_px", "radius px"],
];

function showPicked() {
  const list = $("#light-record");
  list.replaceChildren();
  const picked = tune.picked;
  $("#light-actions").hidden = !(picked && picked.record);
  $("#add-actions").hidden = !(picked && !picked.record);
  if (!picked) return;
  const fields = [["x, y", `${picked.x.toFixed(1)}, ${picked.y.toFixed(1)}`]];
  if (picked.record) {
    for (const [key, label] of SHOWN) {
      const value = picked.record[key];
      if (value === undefined || value === null) continue;
      fields.push([label, typeof value === "number" ? value.toPrecision(4) : String(value)]);
    }
    $("#light-help").textContent =
      picked.kind === "light" ? "A highlight the look stages saw." : "A region the detector rejected.";
  } else {
    $("#light-help").textContent = "No light here: a star can be added, its colour and depth read here.";
  }
  for (const [label, value] of fields) {
    list.append(Object.assign(document.createElement("dt"), { textContent: label }));
    list.append(Object.assign(document.createElement("dd"), { textContent: value }));
  }
}

function edit(change) {
  const { x, y } = tune.picked;
  tune.lights = tune.lights.filter((light) => Math.hypot(light.x - x, light.y - y) > 0.5);
  if (change) tune.lights.push({ x: Math.round(x * 100) / 100, y: Math.round(y * 100) / 100, ...change });
  $("#edits-count").textContent = `${tune.lights.length} light edits in this pair`;
  changed();
}

// Edits not saved: marked on their pair's button, kept when another pair opens, and the page
// asks before it is closed with any.
function canonical(value) {
  if (Array.isArray(value)) return value.map(canonical);
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.keys(value).sort().map((key) => [key, canonical(value[key])]));
  }
  return value;
}

function unsaved(name) {
  const draft = tune.drafts[name];
  if (!draft) return false;
  const entry = tune.state.pairs.find((pair) => pair.name === name);
  const saved = entry.saved || {};
  const same = (a, b) => JSON.stringify(canonical(a)) === JSON.stringify(canonical(b));
  return !same(draft.params, saved.params || {}) || !same(draft.lights, saved.lights || []);
}

function markPairs() {
  for (const button of document.querySelectorAll("#pairs button")) {
    const name = button.dataset.pair;
    button.textContent = unsaved(name) ? `${name} •` : name;
    button.title = unsaved(name) ? "edits not saved" : "";
  }
}

function changed() {
  tune.drafts[tune.pair] = { params: tune.params, lights: tune.lights };
  markPairs();
  refresh();
}

window.addEventListener("beforeunload", (event) => {
  if (Object.keys(tune.drafts).some(unsaved)) {
    event.preventDefault();
    event.returnValue = "";
  }
});

// The controls: a slider and a number per numeric param, a choice, a switch.
function value(node, param, fallback) {
  const given = tune.params[node] && tune.params[node][param];
  return given === undefined ? fallback : given;
}

function setParam(node, param, newValue) {
  tune.params[node] = { ...(tune.params[node] || {}), [param]: newValue };
  changed();
}

// The render node's params are the look, shown first in words; every node's are below.
const LOOK_NAMES = {
  texture: "Star shape (texture)",
  size_fraction: "Star size",
  strength: "Brightness",
  saturation: "Colour",
  rotation_deg: "Rotation",
};

function named(param, look) {
  return (look && LOOK_NAMES[param.name]) || param.label || param.name;
}

function helpLine(param) {
  return Object.assign(document.createElement("small"), { className: "help", textContent: param.help || "" });
}

function numberControl(node, param, current, onChange, look = false) {
  const row = document.createElement("div");
  row.className = "param";
  const label = Object.assign(document.createElement("span"), { textContent: named(param, look) });
  label.title = param.help || "";
  const slider = Object.assign(document.createElement("input"), {
    type: "range", min: param.low, max: param.high, step: param.step, value: current,
  });
  const field = Object.assign(document.createElement("input"), {
    type: "number", min: param.low, step: param.step, value: current,
  });
  slider.dataset.node = node;
  slider.dataset.param = param.name;
  const integer = param.step === 1;
  const take = (text) => {
    const number = integer ? parseInt(text, 10) : parseFloat(text);
    if (Number.isFinite(number)) onChange(number);
  };
  slider.addEventListener("input", () => {
    field.value = slider.value;
    take(slider.value);
  });
  field.addEventListener("change", () => {
    slider.value = field.value;
    take(field.value);
  });
  row.append(label, slider, field);
  if (look) row.append(helpLine(param));
  return row;
}

function buildControls() {
  const look = $("#look");
  look.replaceChildren(Object.assign(document.createElement("legend"), { textContent: "The stars" }));
  const stages = $("#stages");
  stages.replaceChildren();
  const entry = tune.state.pairs.find((pair) => pair.name === tune.pair);
  for (const group of entry.lone ? tune.state.lone_controls : tune.state.controls) {
    const fieldset = document.createElement("fieldset");
    fieldset.append(Object.assign(document.createElement("legend"), {
      textContent: `${group.node} (${group.impl})`,
    }));
    const node = group.node;
    const isLook = (param) => group.stage === "render" && param.name in LOOK_NAMES;
    addControls(look, node, group.params.filter(isLook), true);
    addControls(fieldset, node, group.params.filter((param) => !isLook(param)), false);
    stages.append(fieldset);
  }
}

function addControls(fieldset, node, params, look) {
  for (const param of params) {
    const current = value(node, param.name, param.value);
    if (param.kind === "number") {
      fieldset.append(numberControl(node, param, current, (v) => setParam(node, param.name, v), look));
    } else if (param.kind === "numbers") {
      for (const [entry, number] of Object.entries(current)) {
        const one = { ...param, name: `${param.name}.${entry}`, label: `${param.name} ${entry}` };
        fieldset.append(numberControl(node, one, number, (v) => {
          setParam(node, param.name, { ...value(node, param.name, param.value), [entry]: v });
        }));
      }
    } else if (param.kind === "switch") {
      const row = document.createElement("label");
      row.className = "param";
      const box = Object.assign(document.createElement("input"), { type: "checkbox", checked: current });
      box.dataset.node = node;
      box.dataset.param = param.name;
      box.addEventListener("change", () => setParam(node, param.name, box.checked));
      row.append(box, document.createTextNode(` ${named(param, look)}`));
      fieldset.append(row);
    } else {
      const row = document.createElement("label");
      row.className = "param";
      row.append(Object.assign(document.createElement("span"), { textContent: named(param, look), title: param.help }));
      let input;
      if (param.kind === "choice") {
        input = document.createElement("select");
        for (const choice of param.choices) input.append(new Option(choice, choice, false, choice === current));
        input.addEventListener("change", () => setParam(node, param.name, input.value));
      } else {
        input = Object.assign(document.createElement("input"), { type: "text", value: current });
        input.placeholder = `${param.choices.join(", ")} or a number`;
        input.addEventListener("change", () => {
          const number = parseFloat(input.value);
          setParam(node, param.name, Number.isFinite(number) ? number : input.value.trim());
        });
      }
      input.dataset.node = node;
      input.dataset.param = param.name;
      row.append(input);
      if (look) row.append(helpLine(param));
      fieldset.append(row);
    }
  }
}

function open(name) {
  const entry = tune.state.pairs.find((pair) => pair.name === name);
  const start = tune.drafts[name] || entry.saved || {};
  tune.pair = name;
  tune.params = structuredClone(start.params || {});
  tune.lights = structuredClone(start.lights || []);
  tune.picked = null;
  showPicked();
  for (const button of document.querySelectorAll("#pairs button")) {
    button.classList.toggle("on", button.dataset.pair === name);
  }
  $("#edits-count").textContent = `${tune.lights.length} light edits in this pair`;
  buildControls();
  say(`${name}: opening (its depth is read from the cache, or computed once)…`);
  refresh();
  tune.before = null;
  api("/api/before", { pair: name })
    .then((before) => {
      if (tune.pair === name) tune.before = before.image;
    })
    .catch((error) => say(error.message, true));
}

function showBefore() {
  if (!tune.preview) return;
  const before = $("#show-before").checked && tune.before;
  $("#preview").src = before ? tune.before : tune.preview.image;
  $("#overlay").style.visibility = before ? "hidden" : "";
}

function buildPairs() {
  const nav = $("#pairs");
  nav.replaceChildren();
  for (const pair of tune.state.pairs) {
    const button = Object.assign(document.createElement("button"), { type: "button", textContent: pair.name });
    button.dataset.pair = pair.name;
    button.addEventListener("click", () => open(pair.name));
    nav.append(button);
    if (pair.error) nav.append(Object.assign(document.createElement("div"), { className: "error", textContent: pair.error }));
  }
}

function setZoom(zoom) {
  const stage = $("#stage");
  const image = $("#preview");
  stage.classList.toggle("fit", zoom === "fit");
  image.style.width = zoom === "fit" ? "" : `${image.naturalWidth * Number(zoom)}px`;
  for (const button of document.querySelectorAll("#zoom button")) {
    button.classList.toggle("on", button.dataset.zoom === zoom);
  }
}

async function start() {
  tune.state = await api("/api/state");
  buildPairs();
  $("#preview").addEventListener("click", (event) => {
    if (!tune.preview) return;
    const point = imagePoint(event);
    pick(point.x, point.y, point.reach);
  });
  $("#star-off").addEventListener("click", () => edit({ star: "off" }));
  $("#star-on").addEventListener("click", () => edit({ star: "on" }));
  $("#apply-scale").addEventListener("click", () => edit({ scale: parseFloat($("#star-scale").value) }));
  $("#undo-edit").addEventListener("click", () => edit(null));
  $("#add-star").addEventListener("click", () => edit({ star: "add", radius_px: parseFloat($("#add-radius").value) }));
  $("#show-before").addEventListener("change", showBefore);
  document.addEventListener("keydown", (event) => {
    if (event.key === "b" && !["INPUT", "SELECT"].includes(document.activeElement.tagName)) {
      $("#show-before").checked = !$("#show-before").checked;
      showBefore();
    }
  });
  $("#show-lights").addEventListener("change", drawLights);
  $("#show-rejected").addEventListener("change", drawLights);
  for (const button of document.querySelectorAll("#zoom button")) {
    button.addEventListener("click", () => setZoom(button.dataset.zoom));
  }
  $("#save-pair").addEventListener("click", async () => {
    try {
      const saved = await api("/api/save", { pair: tune.pair, params: tune.params, lights: tune.lights });
      const entry = tune.state.pairs.find((pair) => pair.name === tune.pair);
      entry.saved = { params: structuredClone(tune.params), lights: structuredClone(tune.lights) };
      markPairs();
      say(saved.exists ? `saved ${saved.path}` : `no edits: ${saved.path} removed`);
      document.body.dataset.saved = saved.path;
    } catch (error) {
      say(error.message, true);
    }
  });
  $("#save-pipeline").addEventListener("click", async () => {
    try {
      const saved = await api("/api/save-pipeline", { name: $("#pipeline-name").value, params: tune.params });
      say(`saved ${saved.path}: starfx run SHOOT/ -p ${saved.path}`);
      document.body.dataset.savedPipeline = saved.path;
    } catch (error) {
      say(error.message, true);
    }
  });
  if (tune.state.pairs.length) open(tune.state.pairs[0].name);
}

start().catch((error) => say(error.message, true));
