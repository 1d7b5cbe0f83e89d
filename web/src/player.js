// The report's 3D player: the input cache, the bake (coloured by each vertex's error against the
// input) and an edit's bake, side by side or overlaid, with play/pause, scrub and orbit. Its data
// are inlined in the page by python/skelcache/report/page.py (flow::report computes them); it is
// bundled with three.js at build time (web/package.json), so the page needs no network.
// window.skelcachePlayer is a small API for tests and tools: what the page shows, read back.

import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';

function blobBytes(name) {
  const text = document.getElementById('blob:' + name).textContent.trim();
  const binary = atob(text);
  const bytes = new Uint8Array(binary.length);
  for (let i = 0; i < binary.length; i++) bytes[i] = binary.charCodeAt(i);
  return bytes.buffer;
}

// The colour map of the heat maps (math::raster::COLOUR_MAP, handed over in the document).
function colourOf(map, t) {
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 1, 0), 1) * (map.length - 1);
  const i = Math.min(Math.floor(x), map.length - 2);
  const u = x - i;
  return [0, 1, 2].map((k) => map[i][k] * (1 - u) + map[i + 1][k] * u);
}

function start() {
  const doc = JSON.parse(document.getElementById('skelcache-report').textContent);
  window.skelcacheReport = doc;
  const p = doc.player;
  const n = p.vertices;
  const vertexIds = new Uint32Array(blobBytes('player/vertex_ids'));
  const triangles = new Uint32Array(blobBytes('player/triangles'));
  const container = document.getElementById('player');
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(container.clientWidth, container.clientHeight);
  container.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf3f3f3);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x606060, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(1, 2, 3);
  scene.add(sun);
  // A Z-up stage turned into three.js's Y-up world.
  const world = new THREE.Group();
  if (p.up_axis === 'Z') world.rotation.x = -Math.PI / 2;
  scene.add(world);

  // The stage's horizontal axes: the player follows the character over the ground, so that the
  // panels stay side by side and in view wherever it walks.
  const ground = p.up_axis === 'Z' ? [0, 1] : [0, 2];
  const sequences = p.sequences.map((s) => {
    const data = new Uint16Array(blobBytes(s.blob));
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(n * 3), 3));
    geometry.setAttribute('color', new THREE.BufferAttribute(new Float32Array(n * 3).fill(0.7), 3));
    geometry.setIndex(new THREE.BufferAttribute(triangles, 1));
    const material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });
    const mesh = new THREE.Mesh(geometry, material);
    world.add(mesh);
    return { ...s, data, geometry, mesh, shown: -1 };
  });
  const byName = Object.fromEntries(sequences.map((s) => [s.name, s]));
  // Panel spacing: the largest extent of a first frame over the ground, so that panels do not
  // run into each other whichever way the character faces or the view is turned.
  let width = 0;
  for (const s of sequences) {
    for (const k of ground) {
      let lo = Infinity;
      let hi = -Infinity;
      for (let v = 0; v < n; v++) {
        lo = Math.min(lo, s.data[3 * v + k]);
        hi = Math.max(hi, s.data[3 * v + k]);
      }
      width = Math.max(width, (hi - lo) * p.step[k]);
    }
  }
  function groundCentre(s) {
    const position = s.geometry.attributes.position.array;
    const centre = [0, 0, 0];
    for (const k of ground) {
      let sum = 0;
      for (let v = 0; v < n; v++) sum += position[3 * v + k];
      centre[k] = sum / Math.max(n, 1);
    }
    return centre;
  }
  function place() {
    // Each panel follows its own mesh over the ground (an edit's retimed walk is elsewhere on the
    // path); under the overlay the input follows the bake, so that the two stay registered.
    for (const s of sequences) {
      const followed = overlay && s.name === 'input' && byName.bake ? byName.bake : s;
      const centre = groundCentre(followed);
      s.mesh.position.set((s.slotX || 0) - centre[0], -centre[1], -centre[2]);
    }
  }
  const frameCount = Math.max(...sequences.map((s) => s.frames));
  const confidenceOf = { bake: doc.confidence, edit: doc.edit && doc.edit.confidence };
  let overlay = false;
  let labelled = [];

  function layout() {
    // Side by side along x (the stage's own x, so a Z-up stage turns as a whole), or the input
    // drawn over the bake as a wireframe.
    let slot = 0;
    for (const s of sequences) {
      const onBake = overlay && s.name === 'input' && byName.bake;
      s.mesh.material.wireframe = !!onBake;
      s.mesh.material.vertexColors = !onBake;
      s.mesh.material.color.set(onBake ? 0x333333 : 0xffffff);
      s.mesh.material.needsUpdate = true;
      s.slot = onBake ? -1 : slot++;
    }
    if (overlay && byName.input && byName.bake) byName.input.slot = byName.bake.slot;
    const slots = Math.max(...sequences.map((s) => s.slot)) + 1;
    for (const s of sequences) s.slotX = (s.slot - (slots - 1) / 2) * width * 1.25;
    place();
    const labels = document.getElementById('player-labels');
    labels.innerHTML = '';
    labelled = [];
    for (let i = 0; i < slots; i++) {
      const span = document.createElement('span');
      span.textContent = sequences.filter((s) => s.slot === i).map((s) => s.label).join(' over ');
      labels.appendChild(span);
      labelled.push({ span, sequence: sequences.find((s) => s.slot === i) });
    }
    return slots;
  }

  let current = 0;
  function setFrame(f) {
    current = Math.min(Math.max(Math.round(f), 0), frameCount - 1);
    for (const s of sequences) {
      const fi = Math.min(current, s.frames - 1);
      const position = s.geometry.attributes.position.array;
      const base = fi * n * 3;
      for (let i = 0; i < n * 3; i++) position[i] = p.origin[i % 3] + s.data[base + i] * p.step[i % 3];
      s.geometry.attributes.position.needsUpdate = true;
      s.geometry.computeVertexNormals();
      s.geometry.computeBoundingSphere();
      s.shown = fi;
    }
    colour();
    place();
    document.getElementById('scrub').value = String(current);
    document.getElementById('frame-label').textContent = sequences
      .map((s) => `${s.name} ${(s.start_frame + s.shown).toString()}`)
      .join(' | ');
    render();
  }

  function colour() {
    const input = byName.input;
    for (const s of sequences) {
      const c = s.geometry.attributes.color.array;
      if (s.name === 'bake' && input && input.shown === s.shown) {
        const a = input.geometry.attributes.position.array;
        const b = s.geometry.attributes.position.array;
        for (let v = 0; v < n; v++) {
          const d = Math.hypot(a[3 * v] - b[3 * v], a[3 * v + 1] - b[3 * v + 1], a[3 * v + 2] - b[3 * v + 2]);
          const rgb = colourOf(doc.colour_map, (100 * d) / doc.diagonal / p.error_scale_pct);
          c.set(rgb, 3 * v);
        }
      } else {
        // Grey; an edit's or bake's frame that leaves the training motion turns orange.
        const confidence = confidenceOf[s.name];
        const low = confidence && confidence.per_frame[s.shown] < confidence.threshold;
        c.set(Array.from({ length: n * 3 }, (_, i) => (low ? [0.95, 0.6, 0.25] : [0.72, 0.72, 0.75])[i % 3]));
      }
      s.geometry.attributes.color.needsUpdate = true;
    }
  }

  // A long lens: panels side by side are seen from nearly the same direction.
  const camera = new THREE.PerspectiveCamera(18, container.clientWidth / container.clientHeight, 0.01, 1000);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.addEventListener('change', () => render());
  function frameCamera(slots) {
    const box = new THREE.Box3().setFromObject(world);
    const centre = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3());
    const fit = Math.max(size.y, size.x / camera.aspect) * 1.1;
    const distance = fit / (2 * Math.tan((camera.fov * Math.PI) / 360));
    // From the front and a little above, straight at the middle: with the long lens, panels
    // beside it are seen from nearly the same direction (a long, thin character turns quickly).
    const back = distance + size.z / 2;
    camera.position.set(centre.x, centre.y + back * Math.sin(0.25), centre.z + back * Math.cos(0.25));
    camera.near = distance / 100;
    camera.far = distance * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.update();
    return slots;
  }

  const projected = new THREE.Vector3();
  function render() {
    renderer.render(scene, camera);
    // Each label over its panel: the panel's mesh centre projected to the view.
    for (const { span, sequence } of labelled) {
      if (sequence.geometry.boundingSphere) projected.copy(sequence.geometry.boundingSphere.center);
      sequence.mesh.localToWorld(projected).project(camera);
      span.style.left = `${((projected.x + 1) / 2) * 100}%`;
    }
  }

  let playing = false;
  let last = 0;
  let clock = 0;
  function tick(now) {
    if (!playing) return;
    clock += Math.min(now - (last || now), 200) / 1000;
    last = now;
    const advance = Math.floor(clock * doc.fps);
    if (advance > 0) {
      clock -= advance / doc.fps;
      setFrame((current + advance) % frameCount);
    }
    requestAnimationFrame(tick);
  }
  function play() {
    if (playing) return;
    playing = true;
    last = 0;
    document.getElementById('play').textContent = 'pause';
    requestAnimationFrame(tick);
  }
  function pause() {
    playing = false;
    document.getElementById('play').textContent = 'play';
  }

  const scrub = document.getElementById('scrub');
  scrub.max = String(frameCount - 1);
  scrub.addEventListener('input', () => {
    pause();
    setFrame(Number(scrub.value));
  });
  document.getElementById('play').addEventListener('click', () => (playing ? pause() : play()));
  document.getElementById('overlay').addEventListener('change', (e) => {
    overlay = e.target.checked;
    frameCamera(layout());
    setFrame(current);
  });
  window.addEventListener('resize', () => {
    renderer.setSize(container.clientWidth, container.clientHeight);
    camera.aspect = container.clientWidth / container.clientHeight;
    camera.updateProjectionMatrix();
    render();
  });

  setFrame(0);
  frameCamera(layout());
  setFrame(0);

  window.skelcachePlayer = {
    frameCount,
    sequences: sequences.map((s) => s.name),
    // Original vertex index of each vertex the player shows.
    vertexIds: Array.from(vertexIds),
    setFrame,
    frame: () => current,
    play,
    pause,
    playing: () => playing,
    setOverlay: (on) => {
      document.getElementById('overlay').checked = on;
      overlay = !!on;
      frameCamera(layout());
      setFrame(current);
    },
    // The positions the named sequence's mesh shows now (n x 3, flat), and the frame it shows.
    positions: (name) => Array.from(byName[name].geometry.attributes.position.array),
    shownFrame: (name) => byName[name].shown,
    colours: (name) => Array.from(byName[name].geometry.attributes.color.array),
    ready: true,
  };
}

if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', start);
else start();
