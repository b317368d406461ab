// fibrewrap's interactive 3D view of a run (report.html): bones and fibres in WebGL 1,
// rotate (drag), zoom (wheel), scrub the steps (slider), fibres coloured by tension or
// by fibre. Plain JavaScript, no library; the data is the JSON in #fibrewrap-data.
(function () {
  "use strict";
  var root = document.getElementById("fibrewrap-viewer");
  var canvas = document.getElementById("fibrewrap-canvas");
  var slider = document.getElementById("fibrewrap-step");
  var caption = document.getElementById("fibrewrap-caption");
  var colourBy = document.getElementById("fibrewrap-colour");
  if (!root || !canvas) return;
  var data = JSON.parse(document.getElementById("fibrewrap-data").textContent);
  var gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true });
  if (!gl) {
    root.setAttribute("data-state", "no-webgl");
    caption.textContent = "This browser has no WebGL: the 3D view cannot be drawn here " +
      "(the pictures below show the same steps).";
    return;
  }

  function floats(b64) {
    var bin = atob(b64), bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }
  function ints(b64) {
    var bin = atob(b64), bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Uint32Array(bytes.buffer);
  }
  function hex(c) {
    return [parseInt(c.substr(1, 2), 16) / 255, parseInt(c.substr(3, 2), 16) / 255,
      parseInt(c.substr(5, 2), 16) / 255];
  }

  // --- shaders: Lambert and a little specular from a light at the eye -----------------
  var vs = "attribute vec3 p; attribute vec3 n; attribute vec3 c;" +
    "uniform mat4 mvp; uniform mat4 mv; varying vec3 vn; varying vec3 vc; varying vec3 vp;" +
    "void main(){ gl_Position = mvp * vec4(p, 1.0); vn = mat3(mv) * n; vc = c;" +
    " vp = (mv * vec4(p, 1.0)).xyz; }";
  var fs = "precision mediump float; varying vec3 vn; varying vec3 vc; varying vec3 vp;" +
    "void main(){ vec3 N = normalize(vn); vec3 V = vec3(0.0, 0.0, 1.0);" +
    " float d = abs(dot(N, V)); float s = pow(d, 24.0) * 0.25;" +
    " gl_FragColor = vec4(vc * (0.28 + 0.72 * d) + vec3(s), 1.0); }";
  function compile(type, src) {
    var s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    return s;
  }
  var prog = gl.createProgram();
  gl.attachShader(prog, compile(gl.VERTEX_SHADER, vs));
  gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, fs));
  gl.linkProgram(prog);
  gl.useProgram(prog);
  var loc = {
    p: gl.getAttribLocation(prog, "p"), n: gl.getAttribLocation(prog, "n"),
    c: gl.getAttribLocation(prog, "c"), mvp: gl.getUniformLocation(prog, "mvp"),
    mv: gl.getUniformLocation(prog, "mv")
  };
  var uintIndex = !!gl.getExtension("OES_element_index_uint");

  // --- 4x4 matrices, column-major as WebGL takes them ---------------------------------
  function mul(a, b) {
    var o = new Float32Array(16);
    for (var i = 0; i < 4; i++) for (var j = 0; j < 4; j++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k];
      o[i * 4 + j] = s;
    }
    return o;
  }
  function fromRowMajor(m, off) {
    var o = new Float32Array(16);
    for (var i = 0; i < 4; i++) for (var j = 0; j < 4; j++) o[j * 4 + i] = m[off + i * 4 + j];
    return o;
  }
  function ortho(halfH, aspect, depth) {
    var o = new Float32Array(16);
    o[0] = 1 / (halfH * aspect); o[5] = 1 / halfH; o[10] = -1 / depth; o[15] = 1;
    return o;
  }

  // --- meshes --------------------------------------------------------------------------
  function smoothNormals(pos, idx) {
    var n = new Float32Array(pos.length);
    for (var t = 0; t < idx.length; t += 3) {
      var a = idx[t] * 3, b = idx[t + 1] * 3, c = idx[t + 2] * 3;
      var ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
      var vx = pos[c] - pos[a], vy = pos[c + 1] - pos[a + 1], vz = pos[c + 2] - pos[a + 2];
      var nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      [a, b, c].forEach(function (v) { n[v] += nx; n[v + 1] += ny; n[v + 2] += nz; });
    }
    for (var i = 0; i < n.length; i += 3) {
      var l = Math.hypot(n[i], n[i + 1], n[i + 2]) || 1;
      n[i] /= l; n[i + 1] /= l; n[i + 2] /= l;
    }
    return n;
  }
  function upload(pos, nrm, col, idx) {
    var m = { count: idx.length, buffers: [] };
    [pos, nrm, col].forEach(function (arr) {
      var b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, arr, gl.DYNAMIC_DRAW);
      m.buffers.push(b);
    });
    m.index = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, m.index);
    var big = pos.length / 3 > 65535;
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, big ? new Uint32Array(idx) : new Uint16Array(idx),
      gl.STATIC_DRAW);
    m.type = big ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT;
    return m;
  }
  function release(m) {
    m.buffers.forEach(function (b) { gl.deleteBuffer(b); });
    gl.deleteBuffer(m.index);
  }
  var bones = data.bodies.map(function (b) {
    var pos = floats(b.vertices), idx = ints(b.faces);
    if (pos.length / 3 > 65535 && !uintIndex) return null;
    var col = new Float32Array(pos.length), rgb = hex(b.colour);
    for (var i = 0; i < col.length; i += 3) { col[i] = rgb[0]; col[i + 1] = rgb[1]; col[i + 2] = rgb[2]; }
    return upload(pos, smoothNormals(pos, idx), col, idx);
  });

  // --- fibres as tubes of their radius, rebuilt for each step --------------------------
  var cmap = data.colormap.map(hex);
  function tensionColour(t) {
    var x = Math.min(1, Math.max(0, (t - data.clim[0]) / (data.clim[1] - data.clim[0] || 1)));
    var f = x * (cmap.length - 1), i = Math.min(cmap.length - 2, Math.floor(f)), u = f - i;
    return [0, 1, 2].map(function (k) { return cmap[i][k] * (1 - u) + cmap[i + 1][k] * u; });
  }
  var SIDES = 12;
  function tube(nodes, tension, radius, rgb) {
    var n = nodes.length / 3, pos = [], nrm = [], col = [], idx = [];
    var prev = null;
    for (var k = 0; k < n; k++) {
      var a = Math.max(0, k - 1) * 3, b = Math.min(n - 1, k + 1) * 3;
      var t = [nodes[b] - nodes[a], nodes[b + 1] - nodes[a + 1], nodes[b + 2] - nodes[a + 2]];
      var tl = Math.hypot(t[0], t[1], t[2]) || 1;
      t = [t[0] / tl, t[1] / tl, t[2] / tl];
      // a normal carried along the fibre (parallel transport), so the tube does not twist
      var u = prev || (Math.abs(t[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0]);
      var d = u[0] * t[0] + u[1] * t[1] + u[2] * t[2];
      u = [u[0] - d * t[0], u[1] - d * t[1], u[2] - d * t[2]];
      var ul = Math.hypot(u[0], u[1], u[2]) || 1;
      u = [u[0] / ul, u[1] / ul, u[2] / ul];
      prev = u;
      var v = [t[1] * u[2] - t[2] * u[1], t[2] * u[0] - t[0] * u[2], t[0] * u[1] - t[1] * u[0]];
      var c = rgb || tensionColour(tension[k]);
      for (var s = 0; s < SIDES; s++) {
        var ang = 2 * Math.PI * s / SIDES, ca = Math.cos(ang), sa = Math.sin(ang);
        var w = [ca * u[0] + sa * v[0], ca * u[1] + sa * v[1], ca * u[2] + sa * v[2]];
        pos.push(nodes[k * 3] + radius * w[0], nodes[k * 3 + 1] + radius * w[1],
          nodes[k * 3 + 2] + radius * w[2]);
        nrm.push(w[0], w[1], w[2]);
        col.push(c[0], c[1], c[2]);
      }
      if (k > 0) for (s = 0; s < SIDES; s++) {
        var p0 = (k - 1) * SIDES + s, p1 = (k - 1) * SIDES + (s + 1) % SIDES;
        idx.push(p0, p1, p0 + SIDES, p1, p1 + SIDES, p0 + SIDES);
      }
    }
    return upload(new Float32Array(pos), new Float32Array(nrm), new Float32Array(col), idx);
  }

  // --- camera: orbit about the fibres' centre, orthographic -----------------------------
  var yaw = data.view.yaw, pitch = data.view.pitch, zoom = 1.0;
  var centre = data.view.centre, halfH = data.view.half_height;
  function viewMatrix() {
    // rotate the world so that the camera looks along -z; world +y up at pitch 0
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var ry = new Float32Array([cy, 0, -sy, 0, 0, 1, 0, 0, sy, 0, cy, 0, 0, 0, 0, 1]);
    var rx = new Float32Array([1, 0, 0, 0, 0, cp, sp, 0, 0, -sp, cp, 0, 0, 0, 0, 1]);
    var tr = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -centre[0], -centre[1], -centre[2], 1]);
    return mul(rx, mul(ry, tr));
  }

  var fibres = [];
  var current = -1, poses = null;
  function setStep(i) {
    fibres.forEach(release);
    fibres = [];
    var step = data.steps[i], byFibre = colourBy && colourBy.value === "fibre";
    data.fibres.forEach(function (f, k) {
      var nodes = floats(step.nodes[k]);
      if (!nodes.length || isNaN(nodes[0])) return;
      fibres.push(tube(nodes, floats(step.tension[k]), f.radius, byFibre ? hex(f.colour) : null));
    });
    current = i;
    poses = floats(step.poses);
    caption.textContent = step.label;
    draw();
  }

  function drawMesh(m, model, view, proj) {
    var mv = mul(view, model);
    gl.uniformMatrix4fv(loc.mvp, false, mul(proj, mv));
    gl.uniformMatrix4fv(loc.mv, false, mv);
    [loc.p, loc.n, loc.c].forEach(function (l, k) {
      gl.bindBuffer(gl.ARRAY_BUFFER, m.buffers[k]);
      gl.enableVertexAttribArray(l);
      gl.vertexAttribPointer(l, 3, gl.FLOAT, false, 0, 0);
    });
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, m.index);
    gl.drawElements(gl.TRIANGLES, m.count, m.type, 0);
  }
  var identity = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
  function draw() {
    var w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(1, 1, 1, 1);
    gl.enable(gl.DEPTH_TEST);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    var view = viewMatrix();
    var proj = ortho(halfH / zoom, canvas.width / canvas.height, data.view.depth);
    bones.forEach(function (m, b) {
      if (m) drawMesh(m, fromRowMajor(poses, 16 * b), view, proj);
    });
    fibres.forEach(function (m) { drawMesh(m, identity, view, proj); });
    root.setAttribute("data-state", "drawn");
    root.setAttribute("data-step", String(current));
  }

  // --- interaction ---------------------------------------------------------------------
  var drag = null;
  canvas.addEventListener("pointerdown", function (e) {
    drag = [e.clientX, e.clientY];
    if (canvas.setPointerCapture) canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag) return;
    yaw += 0.01 * (e.clientX - drag[0]);
    pitch = Math.max(-1.55, Math.min(1.55, pitch + 0.01 * (e.clientY - drag[1])));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    zoom = Math.max(0.2, Math.min(20, zoom * Math.exp(-0.001 * e.deltaY)));
    draw();
  }, { passive: false });
  slider.addEventListener("input", function () { setStep(parseInt(slider.value, 10)); });
  if (colourBy) colourBy.addEventListener("change", function () { setStep(current); });
  Array.prototype.forEach.call(root.querySelectorAll("button[data-yaw]"), function (btn) {
    btn.addEventListener("click", function () {
      yaw = parseFloat(btn.getAttribute("data-yaw"));
      pitch = 0; zoom = 1;
      draw();
    });
  });
  window.addEventListener("resize", draw);
  setStep(parseInt(slider.value, 10) || 0);
})();
