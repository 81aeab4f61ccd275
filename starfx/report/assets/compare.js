// starfx compare page: the results large (side by side or one at a time), zoom and pan in sync
// across every picture of a pair (click or wheel into a spot), the flip / slide comparer, F to
// flip.
"use strict";

// Every .view of a pair shares one zoom: scale, and the offset of its top-left corner in
// widths of the view (so views of other sizes, the heat maps, stay on the same spot).
const zooms = {};
document.querySelectorAll(".view").forEach((view) => {
  const group = view.dataset.group;
  zooms[group] = zooms[group] || { scale: 1, x: 0, y: 0, views: [] };
  zooms[group].views.push(view);
  view.zoom = zooms[group];
});

const MIN_SCALE = 0.1, MAX_SCALE = 32;

// Keep getting the pointer's moves outside the view while the button is down (a pointer the
// browser does not track, as a synthetic one, cannot be captured: the drag still works inside).
function capture(view, event) {
  try { view.setPointerCapture(event.pointerId); } catch (error) { /* not a live pointer */ }
}

// The first view of the zoom that shows (one at a time, the others are hidden): its shape is
// the one the zoom is clamped to.
const shownView = (zoom) => zoom.views.find((view) => view.clientWidth > 0) || zoom.views[0];

function showZoom(zoom) {
  for (const view of zoom.views) {
    const width = view.clientWidth;
    view.querySelector(".zoom").style.transform =
      `translate(${zoom.x * width}px, ${zoom.y * width}px) scale(${zoom.scale})`;
  }
  const group = zoom.views[0].dataset.group;
  document.querySelectorAll(`.zoombar[data-group="${CSS.escape(group)}"] .zoom-level`)
    .forEach((label) => { label.textContent = Math.round(zoom.scale * 100) + "%"; });
}

const between = (value, a, b) => Math.min(Math.max(a, b), Math.max(Math.min(a, b), value));

// Larger than its view, a picture covers it; smaller (1:1 in a wide window), it stays inside.
function clampZoom(zoom) {
  const view = shownView(zoom);
  const aspect = view.clientHeight / Math.max(1, view.clientWidth);
  zoom.scale = between(zoom.scale, MIN_SCALE, MAX_SCALE);
  zoom.x = between(zoom.x, 0, 1 - zoom.scale);
  zoom.y = between(zoom.y, 0, (1 - zoom.scale) * aspect);
}

// Zoom by `factor` keeping the point (x, y), in widths of the view from its corner, in place.
function zoomAt(zoom, factor, x, y) {
  const scale = between(zoom.scale * factor, MIN_SCALE, MAX_SCALE);
  zoom.x = x - ((x - zoom.x) / zoom.scale) * scale;
  zoom.y = y - ((y - zoom.y) / zoom.scale) * scale;
  zoom.scale = scale;
  clampZoom(zoom);
  showZoom(zoom);
}

function zoomCentre(zoom, scale) {
  const view = shownView(zoom);
  const aspect = view.clientHeight / Math.max(1, view.clientWidth);
  zoomAt(zoom, scale / zoom.scale, 0.5, 0.5 * aspect);
}

document.querySelectorAll(".view").forEach((view) => {
  const zoom = view.zoom;
  view.addEventListener("wheel", (event) => {
    event.preventDefault();
    const box = view.getBoundingClientRect();
    const factor = Math.pow(1.0015, -event.deltaY);
    zoomAt(zoom, factor, (event.clientX - box.left) / box.width, (event.clientY - box.top) / box.width);
  }, { passive: false });
  let last = null, pressed = null;
  view.addEventListener("pointerdown", (event) => {
    pressed = { x: event.clientX, y: event.clientY };
    if (zoom.scale <= 1) return;  // not enlarged, a comparer's drag moves its split
    capture(view, event);
    last = { x: event.clientX, y: event.clientY };
  });
  view.addEventListener("pointermove", (event) => {
    if (!last || !(event.buttons & 1)) return;
    const width = view.clientWidth;
    zoom.x += (event.clientX - last.x) / width;
    zoom.y += (event.clientY - last.y) / width;
    last = { x: event.clientX, y: event.clientY };
    clampZoom(zoom);
    showZoom(zoom);
  });
  view.addEventListener("pointerup", () => { last = null; });
  // A click (not the end of a drag) zooms into that spot, to the result's own pixels (at least
  // twice), in every view of the pair; a click on an enlarged picture fits it again. The
  // comparer's clicks move its split.
  if (!view.closest(".comparer")) {
    view.addEventListener("click", (event) => {
      const moved = pressed ? Math.hypot(event.clientX - pressed.x, event.clientY - pressed.y) : 0;
      if (moved > 4) return;
      if (zoom.scale > 1.01) { zoomCentre(zoom, 1); return; }
      const image = view.querySelector("img");
      const box = view.getBoundingClientRect();
      const target = Math.max(2, image.naturalWidth / Math.max(1, image.clientWidth));
      zoomAt(zoom, target / zoom.scale, (event.clientX - box.left) / box.width,
        (event.clientY - box.top) / box.width);
    });
  }
  view.addEventListener("dblclick", () => { zoomCentre(zoom, 1); });
});

// Side by side, or one at a time: the buttons of the viewer pick the mode and the picture;
// keys 1 to 9 and the arrows pick one of the viewer last pointed at. The zoom stays.
document.querySelectorAll(".viewer").forEach((viewer) => {
  const frames = Array.from(viewer.querySelectorAll(".frame"));
  const picks = Array.from(viewer.querySelectorAll(".pick"));
  const zoom = zooms[viewer.dataset.group];
  const refresh = () => { if (zoom) { clampZoom(zoom); showZoom(zoom); } };
  const setMode = (mode) => {
    viewer.dataset.mode = mode;
    viewer.querySelectorAll(".mode").forEach((button) => {
      button.classList.toggle("active", button.dataset.mode === mode);
    });
    refresh();
  };
  const show = (index) => {
    const chosen = (index + frames.length) % frames.length;
    frames.forEach((frame, i) => frame.classList.toggle("active", i === chosen));
    picks.forEach((pick, i) => pick.classList.toggle("active", i === chosen));
    viewer.active = chosen;
    setMode("one");
  };
  viewer.active = 0;
  viewer.show = show;
  viewer.querySelectorAll(".mode").forEach((button) => {
    button.addEventListener("click", () => setMode(button.dataset.mode));
  });
  picks.forEach((pick, i) => pick.addEventListener("click", () => show(i)));
  viewer.addEventListener("pointerenter", () => { document.activeViewer = viewer; });
  if (!document.activeViewer) document.activeViewer = viewer;
});

document.querySelectorAll(".zoombar").forEach((bar) => {
  const zoom = zooms[bar.dataset.group];
  if (!zoom) return;
  bar.querySelector(".zoom-in").addEventListener("click", () => zoomCentre(zoom, zoom.scale * 2));
  bar.querySelector(".zoom-out").addEventListener("click", () => zoomCentre(zoom, zoom.scale / 2));
  bar.querySelector(".zoom-fit").addEventListener("click", () => zoomCentre(zoom, 1));
  // 1:1: a pixel of the full-size result on a pixel of the screen, in the widest view.
  bar.querySelector(".zoom-actual").addEventListener("click", () => {
    const widest = zoom.views.reduce((a, b) => (b.clientWidth > a.clientWidth ? b : a));
    const image = widest.querySelector("img");
    zoomCentre(zoom, image.naturalWidth / Math.max(1, image.clientWidth));
  });
});
window.addEventListener("resize", () => { Object.values(zooms).forEach(showZoom); });

document.querySelectorAll(".comparer").forEach((comparer) => {
  const stage = comparer.querySelector(".stage");
  const view = comparer.querySelector(".view");
  const split = comparer.querySelector(".split");
  const images = { left: stage.querySelector("img.left"), right: stage.querySelector("img.right") };
  const tags = { left: comparer.querySelector(".tag-left"), right: comparer.querySelector(".tag-right") };
  const setSplit = (percent) => {
    split.value = percent;
    stage.style.setProperty("--split", percent + "%");
  };
  split.addEventListener("input", () => setSplit(split.value));
  for (const side of ["left", "right"]) {
    const pick = comparer.querySelector(".pick-" + side);
    pick.addEventListener("change", () => {
      images[side].src = pick.value;
      tags[side].textContent = pick.options[pick.selectedIndex].text;
    });
  }
  // Flip shows one picture whole, then the other: the eye catches what changes.
  const flip = () => setSplit(Number(split.value) > 0 ? 0 : 100);
  comparer.querySelector(".flip").addEventListener("click", flip);
  const follow = (event) => {
    const box = stage.getBoundingClientRect();
    setSplit(Math.round(Math.min(1, Math.max(0, (event.clientX - box.left) / box.width)) * 100));
  };
  view.addEventListener("pointerdown", (event) => {
    if (view.zoom.scale > 1) return;  // zoomed: the drag pans
    capture(view, event);
    follow(event);
  });
  view.addEventListener("pointermove", (event) => {
    if (view.zoom.scale <= 1 && event.buttons & 1) follow(event);
  });
  comparer.addEventListener("pointerenter", () => { document.activeComparer = flip; });
  if (!document.activeComparer) document.activeComparer = flip;
});
document.addEventListener("keydown", (event) => {
  const typing = ["INPUT", "SELECT", "TEXTAREA"].includes(event.target.tagName);
  if (typing) return;
  if (event.key.toLowerCase() === "f" && document.activeComparer) {
    document.activeComparer();
  }
  const viewer = document.activeViewer;
  if (!viewer) return;
  if (/^[1-9]$/.test(event.key)) viewer.show(Number(event.key) - 1);
  if (event.key === "ArrowRight") viewer.show(viewer.active + 1);
  if (event.key === "ArrowLeft") viewer.show(viewer.active - 1);
});
