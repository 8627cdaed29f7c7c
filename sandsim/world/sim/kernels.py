"""Taichi kernels of the granular PBD solver (Macklin et al. 2014, "Unified Particle Physics for
Real-Time Applications", ACM TOG 33(4); Sec. 4-6 and 7.1 for granular material).

All kernels take ``ti.ndarray`` arguments, so one compiled kernel serves every scene size in a
process (tests build many scenes), and live in this importable module (Hydra's joblib workers
re-import kernels by module; a kernel defined in ``__main__`` cannot be re-read there).

Per-particle state (``n`` particles, sorted by grid cell now and then for memory locality):

* ``x`` committed positions, ``p`` predicted positions x*, ``v`` velocities (m, m/s), ``xb``
  positions at the last neighbour-list build, ``xa`` the sleep anchor, ``cnt`` the sleep counter
  (substeps within reach of the anchor; asleep when ``cnt >= sleep_steps``), ``pid`` the
  particle's spawn index, ``flag`` per-substep contact flag, ``q`` the snapshot each Jacobi pass
  reads neighbours from;
* ``nb[i, s]``/``nnb[i]`` the neighbour list (all particles within ``d + skin``), ``lam[i, s]``
  the penetration of contact ``s`` summed over a substep's iterations (the normal measure of
  position-level friction), ``lams[i, k]`` the same for the shapes (ground, wall, tool, cylinder).

Parameters: one float array ``prm`` (kernel arguments of vector type cost ~0.15 ms each to
set from Python, an array costs nothing), in blocks of 16: ``prm[0:16]`` (M) material,
``prm[16:32]`` (S) shapes, ``prm[32:48]`` (T) more shapes, ``prm[48:54]`` the domain box
(min corner, max corner) outside which a particle counts as escaped, ``prm[54]`` an absolute
speed limit (m/s; infinite except for gentle preparation of packings).

* ``M`` material: 0 r, 1 d = 2r, 2 shock-propagation k (per diameter of height), 3 mu_s, 4 mu_k,
  5/6 ground mu_s/mu_k, 7/8 tool mu_s/mu_k, 9/10 wall mu_s/mu_k, 11 overlap tolerance (in d) of
  the deep-overlap pass, 12 wake speed (m/s);
* ``S`` shapes: 0-3 wall box x0, x1, y0, y1, 4 walls on, 5 tool on, 6-10 tool pose now (bottom
  edge centre x, y, z, cos yaw, sin yaw), 11-15 tool pose at the start of the substep;
* ``T`` more shapes: 0 tool half thickness, 1 tool half width, 2 tool height, 3 cylinder on,
  4/5 cylinder centre, 6 cylinder radius, 7 cylinder bottom z, 8 tool wake distance (m), 9 the
  most the tool pushes a grain per iteration (m).
"""



import taichi as ti

__all__ = ["MAX_NEIGHBOURS", "N_SHAPES", "SCAN_BLOCK"]

#: Neighbour slots per particle; a dense random packing has about 16 particles within 1.5 d.
MAX_NEIGHBOURS = 32
#: Shape contact slots per particle: ground, wall, tool, cylinder.
N_SHAPES = 4
#: Cells the neighbour grid may have; the grid spans the occupied box only.
MAX_GRID_CELLS = 1 << 21
#: Particles per serial block in reducing kernels: float atomics cost ~70 ns each on the CPU
#: backend, so maxima and counts are reduced per block and combined with one atomic per block.
BLOCK = 64
#: Items per block of the parallel prefix sum (:func:`_exclusive_scan`).
SCAN_BLOCK = 1024

vec3 = ti.math.vec3
P16 = ti.types.vector(16, ti.f32)
V3A = ti.types.ndarray(dtype=ti.math.vec3, ndim=1)
IA = ti.types.ndarray(dtype=ti.i32, ndim=1)
IA2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
FA = ti.types.ndarray(dtype=ti.f32, ndim=1)
FA2 = ti.types.ndarray(dtype=ti.f32, ndim=2)


# ----------------------------------------------------------------------------------------------
# helpers


@ti.func
def _share(zi: ti.f32, zj: ti.f32, k: ti.f32, d: ti.f32, j_asleep: ti.i32) -> ti.f32:
    """Particle i's share ``w_i / (w_i + w_j)`` of a contact correction.

    Shock propagation (Macklin et al. 2014, Sec. 7.1): for the contact solve the mass is scaled
    as ``m*_i = m_i exp(-k h_i)``, ``h`` the height in particle diameters, so with equal masses the
    share is the logistic ``1 / (1 + exp(-k (z_i - z_j) / d))`` (no overflow at any height). A
    sleeping neighbour is immovable (``w_j = 0``, share 1).
    """
    s = 1.0
    if j_asleep == 0:
        s = 1.0 / (1.0 + ti.exp(-k * (zi - zj) / d))
    return s


@ti.func
def _tool_contact(q: vec3, q0: vec3, r: ti.f32, prm: ti.template()):
    """Penetration ``r_eff - dist`` and horizontal push-out normal of a particle at ``q`` against
    the spatula now, a vertical box (blade) of half thickness ``prm[32 + 0]`` along the sweep,
    half width ``prm[32 + 1]`` across it and height ``prm[32 + 2]`` above its bottom edge.

    The push-out direction is horizontal: a sphere whose centre is ``dz`` below the bottom edge
    touches it when its horizontal distance to the blade's footprint is below
    ``sqrt(r^2 - dz^2)``, so the horizontal projection enforces exact non-penetration without
    pressing grains into the table (which would fight the ground constraint).

    A grain whose centre is inside the blade's footprint leaves through the face on the side it
    was on at the start of the substep (``q0`` against the blade's pose then), not through the
    nearest face: a grain pressed into the blade by the pile ahead is pushed back out in front,
    never out behind (which let material leak through a moving blade).
    """
    cx, cy, cz, c, s = prm[16 + 6], prm[16 + 7], prm[16 + 8], prm[16 + 9], prm[16 + 10]
    pen = -1.0
    nrm = vec3(0.0, 0.0, 0.0)
    dz = q.z - cz
    if prm[16 + 5] > 0.5 and dz > -r and dz < prm[32 + 2] + r:
        ht, hw = prm[32 + 0], prm[32 + 1]
        reff = r
        if dz < 0.0:
            reff = ti.sqrt(ti.max(r * r - dz * dz, 0.0))
        dx, dy = q.x - cx, q.y - cy
        lx = c * dx + s * dy
        ly = -s * dx + c * dy
        ex = ti.abs(lx) - ht
        ey = ti.abs(ly) - hw
        nlx, nly = 0.0, 0.0
        if ex > 0.0 or ey > 0.0:
            ox, oy = ti.max(ex, 0.0), ti.max(ey, 0.0)
            dist = ti.sqrt(ox * ox + oy * oy)
            nlx = (1.0 if lx >= 0.0 else -1.0) * ox / dist
            nly = (1.0 if ly >= 0.0 else -1.0) * oy / dist
            pen = reff - dist
        else:
            px, py, pc, ps = prm[16 + 11], prm[16 + 12], prm[16 + 14], prm[16 + 15]
            dx0, dy0 = q0.x - px, q0.y - py
            lx0 = pc * dx0 + ps * dy0
            ly0 = -ps * dx0 + pc * dy0
            sx0 = 1.0 if lx0 >= 0.0 else -1.0
            sy0 = 1.0 if ly0 >= 0.0 else -1.0
            if ti.abs(lx0) - ht >= ti.abs(ly0) - hw:
                pen = reff + ht - sx0 * lx
                nlx = sx0
            else:
                pen = reff + hw - sy0 * ly
                nly = sy0
        nrm = vec3(c * nlx - s * nly, s * nlx + c * nly, 0.0)
    return pen, nrm


@ti.func
def _tool_motion(q: vec3, prm: ti.template()) -> vec3:
    """Displacement over the substep of the spatula's material point now at ``q`` (m)."""
    cx, cy, cz, c, s = prm[16 + 6], prm[16 + 7], prm[16 + 8], prm[16 + 9], prm[16 + 10]
    px, py, pz, pc, ps = prm[16 + 11], prm[16 + 12], prm[16 + 13], prm[16 + 14], prm[16 + 15]
    dx, dy = q.x - cx, q.y - cy
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    prev = vec3(px + pc * lx - ps * ly, py + ps * lx + pc * ly, q.z - cz + pz)
    return q - prev


@ti.func
def _tool_project(q: vec3, q0: vec3, r: ti.f32, prm: ti.template()) -> vec3:
    """Project ``q`` out of the kinematic blade (a hard constraint; see :func:`_tool_contact`).
    A grain whose centre is below the bottom edge (met by a descending blade) is pushed aside at
    most ``prm[32 + 9]``, which keeps the edge from flicking it sideways at metres per second."""
    pen, nrm = _tool_contact(q, q0, r, prm)
    if pen > 0.0:
        push = pen
        if q.z < prm[16 + 8]:
            push = ti.min(pen, prm[32 + 9])
        q += push * nrm
    return q


@ti.func
def _static_shapes(q: vec3, r: ti.f32, prm: ti.template(), lams: ti.template(), i: ti.i32, acc: ti.i32) -> vec3:
    """Project ``q`` out of the cylinder, the walls and the ground, in that order (static shapes
    last, so a moving blade can never push a grain through the table); accumulate penetrations."""
    if prm[32 + 3] > 0.5 and q.z > prm[32 + 7]:
        ex = vec3(q.x - prm[32 + 4], q.y - prm[32 + 5], 0.0)
        rr = ex.norm()
        pen = rr - (prm[32 + 6] - r)
        if pen > 0.0:
            q -= pen * ex / rr
            if acc == 1:
                lams[i, 3] = lams[i, 3] + pen
    if prm[16 + 4] > 0.5:
        pw = 0.0
        if q.x < prm[16 + 0] + r:
            pw += prm[16 + 0] + r - q.x
            q.x = prm[16 + 0] + r
        if q.x > prm[16 + 1] - r:
            pw += q.x - (prm[16 + 1] - r)
            q.x = prm[16 + 1] - r
        if q.y < prm[16 + 2] + r:
            pw += prm[16 + 2] + r - q.y
            q.y = prm[16 + 2] + r
        if q.y > prm[16 + 3] - r:
            pw += q.y - (prm[16 + 3] - r)
            q.y = prm[16 + 3] - r
        if acc == 1 and pw > 0.0:
            lams[i, 1] = lams[i, 1] + pw
    if q.z < r:
        if acc == 1:
            lams[i, 0] = lams[i, 0] + r - q.z
        q.z = r
    return q


@ti.func
def _friction(rt: vec3, L: ti.f32, mu_s: ti.f32, mu_k: ti.f32, w: ti.f32) -> vec3:
    """Position-level friction, Macklin et al. 2014 eqs. (23)-(24): the relative tangential
    displacement ``rt`` is removed entirely while ``|rt| < mu_s * L`` (static), otherwise scaled
    down by ``min(mu_k * L / |rt|, 1)`` (kinetic); particle i takes the share ``w``."""
    lt = rt.norm()
    corr = vec3(0.0, 0.0, 0.0)
    if lt > 1e-12:
        if lt < mu_s * L:
            corr = -w * rt
        else:
            corr = -w * rt * ti.min(mu_k * L / lt, 1.0)
    return corr


# ----------------------------------------------------------------------------------------------
# substep


@ti.func
def _predict(x: ti.template(), p: ti.template(), v: ti.template(), xb: ti.template(), cnt: ti.template(),
             act: ti.template(), na: ti.i32, dt: ti.f32, g: ti.f32, sleep_steps: ti.i32,
             ser: ti.template()) -> ti.f32:
    """Predict (Macklin et al. 2014, Alg. 1): symplectic Euler ``v += dt g``, ``x* = x + dt v``
    for the active (awake at the last build) particles; sleeping ones stay put. Returns the
    largest distance of a predicted position from its place at the last neighbour-list build
    (m); every active particle got its list at that build (woken grains force a rebuild)."""
    moved = 0.0
    ti.loop_config(serialize=ser)
    for blk in range((na + BLOCK - 1) // BLOCK):
        m = 0.0
        for k in range(blk * BLOCK, ti.min(na, blk * BLOCK + BLOCK)):
            i = act[k]
            if cnt[i] >= sleep_steps:
                p[i] = x[i]
                v[i] = vec3(0.0, 0.0, 0.0)
            else:
                vi = v[i]
                vi.z -= g * dt
                v[i] = vi
                pi = x[i] + dt * vi
                p[i] = pi
                m = ti.max(m, (pi - xb[i]).norm())
        ti.atomic_max(moved, m)
    return moved


@ti.kernel
def predict(x: V3A, p: V3A, v: V3A, xb: V3A, cnt: IA, act: IA, na: ti.i32, dt: ti.f32, g: ti.f32,
            sleep_steps: ti.i32, ser: ti.template()) -> ti.f32:
    return _predict(x, p, v, xb, cnt, act, na, dt, g, sleep_steps, ser)


@ti.func
def _contact_shares(x: ti.template(), cnt: ti.template(), nb: ti.template(), nnb: ti.template(),
                    wsh: ti.template(), act: ti.template(), na: ti.i32, prm: ti.template(), sleep_steps: ti.i32,
                    ser: ti.template()):
    """Each contact's share ``w_i / (w_i + w_j)`` for this substep (see :func:`_share`), from the
    heights at the start of the substep (mass scaling is fixed per substep, as in Macklin et al.
    2014, Sec. 7.1); computed once instead of in every iteration (one ``exp`` per contact)."""
    d, k = prm[1], prm[2]
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        if cnt[i] < sleep_steps:
            for s in range(nnb[i]):
                j = nb[i, s]
                wsh[i, s] = _share(x[i].z, x[j].z, k, d, ti.cast(cnt[j] >= sleep_steps, ti.i32))


@ti.kernel
def contact_shares(x: V3A, cnt: IA, nb: IA2, nnb: IA, wsh: FA2, act: IA, na: ti.i32, prm: FA, sleep_steps: ti.i32):
    _contact_shares(x, cnt, nb, nnb, wsh, act, na, prm, sleep_steps, False)


@ti.func
def _prestabilise(x: ti.template(), p: ti.template(), q: ti.template(), cnt: ti.template(), nb: ti.template(),
                  nnb: ti.template(), wsh: ti.template(), lams: ti.template(), act: ti.template(), na: ti.i32,
                  prm: ti.template(), sleep_steps: ti.i32, ser: ti.template(), shares: ti.template()):
    """Pre-stabilisation (Macklin et al. 2014, Sec. 5.2): solve contacts on the current positions
    x and apply the same correction to x and x*, which removes initial overlap without turning it
    into velocity (spawned or deeply pressed piles do not explode). Neighbours are read from the
    snapshot ``q`` of x (a Jacobi pass: no write races, independent of order and threads).

    With ``shares`` the pass first computes each contact's share, as :func:`_contact_shares`
    does, from the same heights (the snapshot holds every committed position here), saving a
    pass over the lists."""
    r, d, k = prm[0], prm[1], prm[2]
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        if cnt[i] < sleep_steps:
            x0 = x[i]
            xi = x0
            m = nnb[i]
            if ti.static(shares):
                for s in range(m):
                    j = nb[i, s]
                    wsh[i, s] = _share(x0.z, q[j].z, k, d, ti.cast(cnt[j] >= sleep_steps, ti.i32))
            for s in range(m):
                j = nb[i, s]
                dv = xi - q[j]
                d2 = dv.dot(dv)
                if d2 < d * d:
                    dist = ti.sqrt(d2)
                    nrm = vec3(0.0, 0.0, 1.0)
                    if dist > 1e-9:
                        nrm = dv / dist
                    xi += wsh[i, s] * (d - dist) * nrm
            xi = _static_shapes(xi, r, prm, lams, i, 0)
            x[i] = xi
            p[i] = p[i] + xi - x0


@ti.kernel
def prestabilise(x: V3A, p: V3A, q: V3A, cnt: IA, nb: IA2, nnb: IA, wsh: FA2, lams: FA2, act: IA, na: ti.i32,
                 prm: FA, sleep_steps: ti.i32):
    _snapshot(x, q, act, na, True)
    _prestabilise(x, p, q, cnt, nb, nnb, wsh, lams, act, na, prm, sleep_steps, False, False)


@ti.func
def _snapshot(p: ti.template(), q: ti.template(), act: ti.template(), na: ti.i32, ser: ti.template()):
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        q[i] = p[i]


@ti.func
def _solve_contacts(x: ti.template(), p: ti.template(), q: ti.template(), cnt: ti.template(), nb: ti.template(), nnb: ti.template(),
                    wsh: ti.template(), lam: ti.template(), lams: ti.template(), act: ti.template(), na: ti.i32, prm: ti.template(),
                    sleep_steps: ti.i32, ser: ti.template()):
    """One Jacobi contact iteration on x*: neighbours are read from the snapshot ``q``; a
    particle applies its own contacts one after the other, nearest first.

    Contact ``C = |x_i - x_j| - d >= 0`` (Macklin et al. 2014, eq. 21); each particle moves by its
    shock-propagation share of the violation along the normal, writing only its own position (so
    the parallel loop has no write races; reads of neighbours see partly updated positions, as in
    chaotic relaxation). Then the moving spatula, then the static shapes.
    """
    r, d, k = prm[0], prm[1], prm[2]
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        if cnt[i] < sleep_steps:
            pi = p[i]
            m = nnb[i]
            for s in range(m):
                j = nb[i, s]
                dv = pi - q[j]
                d2 = dv.dot(dv)
                if d2 < d * d:
                    dist = ti.sqrt(d2)
                    nrm = vec3(0.0, 0.0, 1.0)
                    if dist > 1e-9:
                        nrm = dv / dist
                    c = d - dist
                    pi += wsh[i, s] * c * nrm
                    lam[i, s] = lam[i, s] + c
            q1 = _tool_project(pi, x[i], r, prm)
            lams[i, 2] = lams[i, 2] + (q1 - pi).norm()
            pi = q1
            pi = _static_shapes(pi, r, prm, lams, i, 1)
            p[i] = pi


@ti.kernel
def solve_contacts(x: V3A, p: V3A, q: V3A, cnt: IA, nb: IA2, nnb: IA, wsh: FA2, lam: FA2, lams: FA2, act: IA, na: ti.i32,
                   prm: FA, sleep_steps: ti.i32):
    _snapshot(p, q, act, na, True)
    _solve_contacts(x, p, q, cnt, nb, nnb, wsh, lam, lams, act, na, prm, sleep_steps, False)


@ti.func
def _friction_pass(x: ti.template(), p: ti.template(), q: ti.template(), cnt: ti.template(), nb: ti.template(),
                   nnb: ti.template(), wsh: ti.template(), lam: ti.template(), lams: ti.template(), flag: ti.template(),
                   act: ti.template(), na: ti.i32, prm: ti.template(), sleep_steps: ti.i32, ser: ti.template()):
    """One friction pass after the contact iterations, with each contact's summed penetration as
    the normal measure (Macklin et al. 2014, eqs. 23-24, applied once per substep: friction in
    every iteration locked piles at about 45 degrees in an earlier prototype). Relative motion is
    measured against the neighbour's motion, the table (static), the walls or the spatula's own
    motion at the contact point. Clears the accumulators for the next substep."""
    r, d, k = prm[0], prm[1], prm[2]
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        if cnt[i] < sleep_steps:
            pi = p[i]
            xi = x[i]
            touched = 0
            m = nnb[i]
            for s in range(m):
                L = lam[i, s]
                if L > 0.0:
                    touched = 1
                    j = nb[i, s]
                    pj = q[j]
                    dv = pi - pj
                    dist = dv.norm()
                    if dist > 1e-9:
                        nrm = dv / dist
                        rel = (pi - xi) - (pj - x[j])
                        rt = rel - rel.dot(nrm) * nrm
                        pi += _friction(rt, L, prm[3], prm[4], wsh[i, s])
                    lam[i, s] = 0.0
            L = lams[i, 0]
            if L > 0.0:  # table
                touched = 1
                rel = pi - xi
                pi += _friction(vec3(rel.x, rel.y, 0.0), L, prm[5], prm[6], 1.0)
                lams[i, 0] = 0.0
            L = lams[i, 1]
            if L > 0.0:  # walls: remove the normal component of every wall touched
                touched = 1
                rel = pi - xi
                if pi.x < prm[16 + 0] + 1.01 * r or pi.x > prm[16 + 1] - 1.01 * r:
                    rel.x = 0.0
                if pi.y < prm[16 + 2] + 1.01 * r or pi.y > prm[16 + 3] - 1.01 * r:
                    rel.y = 0.0
                pi += _friction(rel, L, prm[9], prm[10], 1.0)
                lams[i, 1] = 0.0
            L = lams[i, 2]
            if L > 0.0:  # spatula
                touched = 1
                pen, nrm = _tool_contact(pi, xi, r * 1.01, prm)
                rel = (pi - xi) - _tool_motion(pi, prm)
                rt = rel - rel.dot(nrm) * nrm
                pi += _friction(rt, L, prm[7], prm[8], 1.0)
                lams[i, 2] = 0.0
            L = lams[i, 3]
            if L > 0.0:  # lifting cylinder: treated like a wall
                touched = 1
                ex = vec3(pi.x - prm[32 + 4], pi.y - prm[32 + 5], 0.0)
                nrm = ex / ti.max(ex.norm(), 1e-9)
                rel = pi - xi
                rt = rel - rel.dot(nrm) * nrm
                pi += _friction(rt, L, prm[9], prm[10], 1.0)
                lams[i, 3] = 0.0
            if touched == 1:
                # friction (the table's above all) must not drag a grain back into the blade: the
                # kinematic blade wins, the grain slides along with it
                pi = _static_shapes(_tool_project(pi, xi, r, prm), r, prm, lams, i, 0)
            p[i] = pi
            flag[i] = touched


@ti.kernel
def friction(x: V3A, p: V3A, q: V3A, cnt: IA, nb: IA2, nnb: IA, wsh: FA2, lam: FA2, lams: FA2, flag: IA, act: IA, na: ti.i32,
             prm: FA, sleep_steps: ti.i32):
    _snapshot(p, q, act, na, True)
    _friction_pass(x, p, q, cnt, nb, nnb, wsh, lam, lams, flag, act, na, prm, sleep_steps, False)


@ti.func
def _deep_overlap_pass(x: ti.template(), p: ti.template(), q: ti.template(), cnt: ti.template(), nb: ti.template(),
                       nnb: ti.template(), wsh: ti.template(), lams: ti.template(), mark: ti.template(),
                       act: ti.template(), na: ti.i32, prm: ti.template(), sleep_steps: ti.i32, ser: ti.template(),
                       k_pass: ti.i32):
    """After friction, remove only the part of an overlap beyond ``prm[11] * d`` (1 % of d).

    Static friction against the table resists the horizontal separation of two bottom-layer
    grains, so a rare pair stayed 2-3 % overlapped and went to sleep that way; this pass bounds
    such pairs without touching ordinary contacts (a full frictionless pass after the friction
    pass made piles creep at 18-25 degrees in an earlier prototype). The shift goes to x and x*
    alike, so it adds no velocity (a velocity kick here kept single grains jittering).

    Pass ``k_pass`` (1, 2, ...) visits only the grains that pass ``k_pass - 1`` moved or that
    list one it moved (``mark``, cleared before pass 1; lists are symmetric): any other grain and
    all its neighbours are where they were when it last found nothing to fix, so it would not
    move. Exactly the result of visiting every grain (``k_pass = 0``, for tests), at the cost of
    one pass plus the few grains that move. ``k_pass`` is a run-time value, so the passes of a
    substep can be one rolled loop (:func:`_substep`)."""
    r, d = prm[0], prm[1]
    tol = prm[11] * d
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        # a mark written by a neighbour during this pass reads as ``k_pass``: still >= k_pass - 1
        if cnt[i] < sleep_steps and (k_pass <= 1 or mark[i] >= k_pass - 1):
            pi = p[i]
            moved = 0
            m = nnb[i]
            for s in range(m):
                dv = pi - q[nb[i, s]]
                d2 = dv.dot(dv)
                if d2 < (d - tol) * (d - tol):
                    dist = ti.sqrt(d2)
                    nrm = vec3(0.0, 0.0, 1.0)
                    if dist > 1e-9:
                        nrm = dv / dist
                    pi += wsh[i, s] * (d - tol - dist) * nrm
                    moved = 1
            if moved == 1:
                pi = _static_shapes(_tool_project(pi, x[i], r, prm), r, prm, lams, i, 0)
                x[i] = x[i] + pi - p[i]  # as in pre-stabilisation: a positional fix, no velocity
                p[i] = pi
                mark[i] = k_pass
                for s in range(m):
                    mark[nb[i, s]] = k_pass


@ti.func
def _update(x: ti.template(), p: ti.template(), v: ti.template(), xb: ti.template(), xa: ti.template(), cnt: ti.template(),
            flag: ti.template(), nb: ti.template(), nnb: ti.template(), act: ti.template(), na: ti.i32,
            n: ti.i32, dt: ti.f32, vcap: ti.f32, damp: ti.f32, v_sleep: ti.f32,
            sleep_steps: ti.i32, prm: ti.template(), out: ti.template(), ser: ti.template()):
    """Velocity update ``v = (x* - x) / dt`` and commit (Macklin et al. 2014, Alg. 1), with

    * a speed clamp: contact corrections may not speed a particle up beyond
      ``max(|v_predicted|, vcap)`` (deep overlaps otherwise turn into 5-15 m/s ejections), while
      free flight is untouched;
    * damping ``v *= damp`` for particles in contact;
    * sleeping: a particle slower than ``v_sleep`` for ``sleep_steps`` substeps sleeps (immovable
      until woken); an awake particle faster than ``prm[12]`` wakes the sleeping grains it
      touches, and nothing sleeps within the wake distance of a moving spatula.

    ``out``: 0 max speed, 1 max distance from the last neighbour build, 2 count of non-finite or
    escaped particles, 3 awake particles, 4 particles woken (their lists need a rebuild).
    """
    r = prm[0]
    d = prm[1]
    for a in ti.static(range(5)):
        out[a] = 0.0
    ti.loop_config(serialize=ser)
    for blk in range((na + BLOCK - 1) // BLOCK):
        vmax, dmax, nbad, nawake = 0.0, 0.0, 0, 0
        for kk in range(blk * BLOCK, ti.min(na, blk * BLOCK + BLOCK)):
            i = act[kk]
            near_tool = 0
            if prm[16 + 5] > 0.5:
                pen, nrm = _tool_contact(x[i], x[i], r + prm[32 + 8], prm)
                if pen > 0.0:
                    near_tool = 1
            if cnt[i] < sleep_steps:
                pi = p[i]
                vn = (pi - x[i]) / dt
                sp = vn.norm()
                cap = ti.min(ti.max(v[i].norm(), vcap), prm[54])
                if sp > cap:
                    vn *= cap / sp
                if flag[i] == 1:
                    vn *= damp
                sp = vn.norm()
                bad = 0
                if not (sp < 1e30):  # NaN or inf
                    bad = 1
                for a in ti.static(range(3)):
                    if not (pi[a] >= prm[48 + a] and pi[a] <= prm[51 + a]):
                        bad = 1
                if bad == 1:
                    nbad += 1
                x[i] = pi
                # sleeping by displacement: a grain that stays within ``v_sleep * sleep_steps * dt``
                # of its anchor for ``sleep_steps`` substeps (mean speed below v_sleep) sleeps; an
                # instantaneous-speed test kept grains that jitter in place by 0.01 mm awake
                if near_tool == 1 or (pi - xa[i]).norm() > v_sleep * dt * sleep_steps:
                    cnt[i] = 0
                    xa[i] = pi
                else:
                    cnt[i] = cnt[i] + 1
                if cnt[i] >= sleep_steps:
                    vn = vec3(0.0, 0.0, 0.0)
                v[i] = vn
                vmax = ti.max(vmax, sp)
                dmax = ti.max(dmax, (pi - xb[i]).norm())
                nawake += 1
        ti.atomic_max(out[0], vmax)
        ti.atomic_max(out[1], dmax)
        ti.atomic_add(out[2], ti.cast(nbad, ti.f32))
        ti.atomic_add(out[3], ti.cast(nawake, ti.f32))
    # waking, after every position is committed (a separate loop: deterministic on any number of
    # threads; two grains waking the same neighbour both write 0)
    ti.loop_config(serialize=ser)
    for blk in range((na + BLOCK - 1) // BLOCK):
        nwoken = 0
        for kk in range(blk * BLOCK, ti.min(na, blk * BLOCK + BLOCK)):
            i = act[kk]
            if cnt[i] < sleep_steps and v[i].norm() > prm[12]:
                for s in range(nnb[i]):
                    j = nb[i, s]
                    if cnt[j] >= sleep_steps and (x[i] - x[j]).norm() < 1.05 * d:
                        cnt[j] = 0
                        nwoken += 1
        ti.atomic_add(out[4], ti.cast(nwoken, ti.f32))
    if prm[16 + 5] > 0.5:  # the moving spatula wakes sleeping grains near it (a serial loop)
        for blk in range((n + BLOCK - 1) // BLOCK):
            nw = 0
            for i in range(blk * BLOCK, ti.min(n, blk * BLOCK + BLOCK)):
                if cnt[i] >= sleep_steps:
                    pen, nrm = _tool_contact(x[i], x[i], r + prm[32 + 8], prm)
                    if pen > 0.0:
                        cnt[i] = 0
                        nw += 1
            ti.atomic_add(out[4], ti.cast(nw, ti.f32))


@ti.kernel
def update(x: V3A, p: V3A, v: V3A, xb: V3A, xa: V3A, cnt: IA, flag: IA, nb: IA2, nnb: IA, act: IA, na: ti.i32, n: ti.i32,
           dt: ti.f32, vcap: ti.f32, damp: ti.f32, v_sleep: ti.f32, sleep_steps: ti.i32, prm: FA, out: FA):
    _update(x, p, v, xb, xa, cnt, flag, nb, nnb, act, na, n, dt, vcap, damp, v_sleep, sleep_steps, prm, out, False)


@ti.kernel
def set_sleep(cnt: IA, n: ti.i32, value: ti.i32):
    for i in range(n):
        cnt[i] = value


# ----------------------------------------------------------------------------------------------
# neighbour search: counting sort by cell over the occupied box, then a fixed-size neighbour list


@ti.func
def _exclusive_scan(src: ti.template(), dst: ti.template(), dst2: ti.template(), bsum: ti.template(),
                    m: ti.i32) -> ti.i32:
    """Exclusive prefix sum ``dst[k] = dst2[k] = sum(src[0:k])`` for ``k < m`` (``src`` may be
    ``dst``), returns ``sum(src[0:m])``. Work-efficient in three loops, for the GPU: parallel sums
    of blocks of :data:`SCAN_BLOCK` items, a serial scan of the block sums (``m / 1024`` of them),
    parallel scans inside the blocks. Integer sums: the result is exact on any number of threads."""
    nblk = (m + SCAN_BLOCK - 1) // SCAN_BLOCK
    for b in range(nblk):
        t = 0
        for c in range(b * SCAN_BLOCK, ti.min(m, b * SCAN_BLOCK + SCAN_BLOCK)):
            t += src[c]
        bsum[b] = t
    total = 0
    ti.loop_config(serialize=True)
    for b in range(nblk):
        t = bsum[b]
        bsum[b] = total
        total += t
    for b in range(nblk):
        t = bsum[b]
        for c in range(b * SCAN_BLOCK, ti.min(m, b * SCAN_BLOCK + SCAN_BLOCK)):
            a = src[c]
            dst[c] = t
            dst2[c] = t
            t += a
    return total


@ti.func
def _cell(q: vec3, org: vec3, inv_cell: ti.f32, dims: ti.math.ivec3) -> ti.math.ivec3:
    c = ti.cast(ti.floor((q - org) * inv_cell), ti.i32)
    return ti.math.clamp(c, 0, dims - 1)


@ti.func
def _rebuild(x: ti.template(), p: ti.template(), q: ti.template(), v: ti.template(), xa: ti.template(),
             cnt: ti.template(), pid: ti.template(), x2: ti.template(), v2: ti.template(), xa2: ti.template(),
             cnt2: ti.template(), pid2: ti.template(), cid: ti.template(), perm: ti.template(), order: ti.template(),
             act: ti.template(), xb: ti.template(), nb: ti.template(), nnb: ti.template(),
             lam: ti.template(), count: ti.template(), start: ti.template(), cursor: ti.template(),
             gout: ti.template(), bsum: ti.template(), n: ti.i32, radius: ti.f64, sleep_steps: ti.i32, everyone: ti.i32,
             resort: ti.i32, ser: ti.template(), light: ti.template(), par: ti.template()):
    """Sort the particles by grid cell and rebuild the neighbour lists of the active particles
    (``n = 0``: nothing happens). Returns ``(na, largest neighbour count, positions finite)``.

    1. the grid spans the occupied box of the predicted positions ``p`` with cells of side
       ``radius = d + skin`` (larger when that box would need more than ``MAX_GRID_CELLS``);
    2. counting sort by cell, z slowest (bottom first); with ``resort`` the particle data itself is
       moved into cell order (memory locality; ``q`` serves as scratch), else only the index list
       ``order`` is built; both sorts are stable (serial);
    3. the snapshot ``q`` of every particle is set to its committed position ``x`` (what the
       passes read for the grains that sleep from now on);
    4. the active list: awake particles (all with ``everyone``) in cell order;
    5. for each active particle all particles within ``radius`` (the 27 cells around it),
       nearest first (:func:`_neighbour_list`).

    With ``par`` (GPU) no loop over particles or cells is serial: the prefix sums are
    :func:`_exclusive_scan`, each particle takes a slot of its cell with an atomic increment and
    each cell's slots are then sorted by particle index, which gives exactly the order of the
    stable serial sort; the active list is compacted through a prefix sum of the awake flags (in
    ``cid``, free by then). The same particles and lists result either way (tested on the CPU).
    """
    for a in ti.static(range(3)):
        gout[a] = 1e30
        gout[3 + a] = -1e30
    gout[6] = 0.0
    ti.loop_config(serialize=light)
    for blk in range((n + BLOCK - 1) // BLOCK):
        lo = vec3(1e30, 1e30, 1e30)
        hi = vec3(-1e30, -1e30, -1e30)
        for i in range(blk * BLOCK, ti.min(n, blk * BLOCK + BLOCK)):
            lo = ti.min(lo, p[i])
            hi = ti.max(hi, p[i])
        for a in ti.static(range(3)):
            ti.atomic_min(gout[a], lo[a])
            ti.atomic_max(gout[3 + a], hi[a])
    # the grid, in double precision (the box may be large, the cells small)
    lo = vec3(gout[0], gout[1], gout[2])
    hi = vec3(gout[3], gout[4], gout[5])
    finite = 1
    for a in ti.static(range(3)):
        if n > 0 and not (ti.abs(lo[a]) < 1e30 and ti.abs(hi[a]) < 1e30):  # NaN fails both
            finite = 0
    valid = n > 0 and finite == 1
    ext = ti.Vector([ti.cast(hi[a], ti.f64) - ti.cast(lo[a], ti.f64) for a in ti.static(range(3))])
    if not valid:
        ext = ti.Vector([ti.cast(0.0, ti.f64)] * 3)
    cell = radius
    dims_f = ti.floor(ext / cell) + 1.0
    if dims_f[0] * dims_f[1] * dims_f[2] > ti.cast(MAX_GRID_CELLS, ti.f64):
        grow = ti.cast(101, ti.f64) / ti.cast(100, ti.f64)
        vol = (ext[0] + radius) * (ext[1] + radius) * (ext[2] + radius)
        y = vol / ti.cast(MAX_GRID_CELLS, ti.f64)
        # the cube root: a single-precision estimate refined by Newton steps in double precision
        # (Vulkan's SPIR-V has no double-precision pow)
        c3 = ti.cast(ti.pow(ti.cast(y, ti.f32), 1.0 / 3.0), ti.f64)
        for _ in ti.static(range(3)):
            c3 = c3 - (c3 * c3 * c3 - y) / (3.0 * c3 * c3)
        cell = ti.max(radius, c3 * grow)
        dims_f = ti.floor(ext / cell) + 1.0
    dims = ti.math.ivec3(ti.cast(dims_f[0], ti.i32), ti.cast(dims_f[1], ti.i32), ti.cast(dims_f[2], ti.i32))
    inv_cell = ti.cast(ti.cast(1, ti.f64) / cell, ti.f32)
    n_cells = dims[0] * dims[1] * dims[2]
    n_sort = n
    if not valid:
        n_cells, n_sort = 0, 0
    n_scatter, n_order = 0, n_sort
    if resort == 1:
        n_scatter, n_order = n_sort, 0
    # counting sort
    ti.loop_config(serialize=light)
    for c in range(n_cells):
        count[c] = 0
    ti.loop_config(serialize=light)
    for i in range(n_sort):
        c = _cell(p[i], lo, inv_cell, dims)
        lin = (c[2] * dims[1] + c[1]) * dims[0] + c[0]  # z slowest: sorted order runs bottom to top
        cid[i] = lin
        ti.atomic_add(count[lin], 1)
    if ti.static(par):
        _exclusive_scan(count, start, cursor, bsum, n_cells)
        for i0 in range(n_sort):
            i = i0
            if ti.static(par == 2):  # tests: slots claimed against the index order, as GPU threads may
                i = n_sort - 1 - i0
            order[ti.atomic_add(cursor[cid[i]], 1)] = i
        for c in range(n_cells):  # each cell's slots by particle index: the stable order
            a0, m = start[c], count[c]
            for a in range(a0 + 1, a0 + m):
                ia = order[a]
                b = a - 1
                while b >= a0 and order[b] > ia:
                    order[b + 1] = order[b]
                    b -= 1
                order[b + 1] = ia
        for k in range(n_scatter):
            perm[order[k]] = k
    else:
        total = 0
        ti.loop_config(serialize=True)
        for c in range(n_cells):
            start[c] = total
            cursor[c] = total
            total += count[c]
        ti.loop_config(serialize=True)  # a stable sort: the same order on any number of threads
        for i in range(n_scatter):
            c = cid[i]
            perm[i] = cursor[c]
            cursor[c] = cursor[c] + 1
    ti.loop_config(serialize=light)
    for i in range(n_scatter):
        k = perm[i]
        x2[k], q[k], v2[k], xa2[k], cnt2[k], pid2[k] = x[i], p[i], v[i], xa[i], cnt[i], pid[i]
    ti.loop_config(serialize=light)
    for i in range(n_scatter):
        x[i], p[i], v[i], xa[i], cnt[i], pid[i] = x2[i], q[i], v2[i], xa2[i], cnt2[i], pid2[i]
        order[i] = i
    if ti.static(not par):
        ti.loop_config(serialize=True)  # a stable sort: the same order on any number of threads
        for i in range(n_order):
            c = cid[i]
            order[cursor[c]] = i
            cursor[c] = cursor[c] + 1
    ti.loop_config(serialize=light)
    for i in range(n_sort):
        # the snapshot of the particles that sleep from now on: their committed position (a
        # grain that fell asleep in the last substep would otherwise keep, in the snapshot its
        # neighbours read, its place from before that substep's last overlap-bound pass)
        q[i] = x[i]
    # the active list, in cell order
    na = 0
    if ti.static(par):
        for k in range(n_sort):
            cid[k] = ti.cast(everyone == 1 or cnt[order[k]] < sleep_steps, ti.i32)
        na = _exclusive_scan(cid, cid, cid, bsum, n_sort)
        for k in range(n_sort):
            i = order[k]
            if everyone == 1 or cnt[i] < sleep_steps:
                act[cid[k]] = i
    else:
        ti.loop_config(serialize=True)  # serial compaction, a few microseconds per 10k particles
        for k in range(n_sort):
            i = order[k]
            if everyone == 1 or cnt[i] < sleep_steps:
                act[na] = i
                na += 1
    r2 = ti.cast(radius, ti.f32) * ti.cast(radius, ti.f32)
    ti.loop_config(serialize=ser)
    for kk in range(na):
        i = act[kk]
        k = _neighbour_list(i, p, order, start, count, nb, nnb, lam, lo, inv_cell, dims, r2)
        xb[i] = p[i]
        if ti.cast(k, ti.f32) > gout[6]:  # read first: float atomics are slow on the CPU
            ti.atomic_max(gout[6], ti.cast(k, ti.f32))
    return na, ti.cast(gout[6], ti.i32), finite


@ti.func
def _neighbour_list(i: ti.i32, p: ti.template(), order: ti.template(), start: ti.template(), count: ti.template(),
                    nb: ti.template(), nnb: ti.template(), lam: ti.template(), org: vec3, inv_cell: ti.f32,
                    dims: ti.math.ivec3, r2: ti.f32) -> ti.i32:
    """Particle i's list: every particle within ``sqrt(r2)`` in the 27 cells around it (cells of
    side >= that radius), nearest first; ``lam`` cleared. The list stays valid until the particle
    or a neighbour moves by half the skin. Returns the count (beyond ``MAX_NEIGHBOURS``: the
    packing is crushed; the list keeps the first ``MAX_NEIGHBOURS`` found)."""
    pi = p[i]
    c = _cell(pi, org, inv_cell, dims)
    # collected into local arrays with their squared distances, sorted there, written once
    ids = ti.Vector([0] * (MAX_NEIGHBOURS + 1), dt=ti.i32)
    keys = ti.Vector([0.0] * (MAX_NEIGHBOURS + 1), dt=ti.f32)
    k = 0
    # the 27 cells around as 9 rows along x: cells x-1..x+1 of a row are consecutive in the cell
    # order, so each row is one contiguous range of ``order``
    x_lo, x_hi = ti.max(c[0] - 1, 0), ti.min(c[0] + 1, dims[0] - 1)
    for be in range(9):  # a loop, not 9 copies (a smaller kernel); rows in the order b, e = -1..1, e fastest
        cy, cz = c[1] + be // 3 - 1, c[2] + be % 3 - 1
        if cy >= 0 and cz >= 0 and cy < dims[1] and cz < dims[2]:
            row = (cz * dims[1] + cy) * dims[0]
            for q in range(start[row + x_lo], start[row + x_hi] + count[row + x_hi]):
                # branch-free: every candidate is written to slot k (slot MAX_NEIGHBOURS takes
                # the overflow), only a neighbour advances k; about a fifth of the candidates are
                # neighbours, so a branch here is mispredicted often
                j = order[q]
                dv = pi - p[j]
                d2 = dv.norm_sqr()
                slot = ti.min(k, MAX_NEIGHBOURS)
                ids[slot] = j
                keys[slot] = d2
                k += ti.cast((d2 < r2) & (j != i), ti.i32)
    m = ti.min(k, MAX_NEIGHBOURS)
    # nearest first: every pass accumulates a particle's contacts in list order, and an order tied
    # to the grid (cells at -x, -y first) drifted material towards -x and -y (2-6 cm over a 20 cm
    # sweep); distance order has no preferred direction. A stable rank sort, branch-free: entry a
    # goes to the number of entries nearer than it, or as near and found before it (m^2
    # comparisons of ~9-16 entries, cheaper than an insertion sort's mispredicted branches)
    for a in range(m):
        ka = keys[a]
        rank = 0
        for b in range(m):
            rank += ti.cast((keys[b] < ka) | ((keys[b] == ka) & (b < a)), ti.i32)
        nb[i, rank] = ids[a]
        lam[i, a] = 0.0
    nnb[i] = m
    return k


@ti.kernel
def rebuild_lists(x: V3A, p: V3A, q: V3A, v: V3A, xa: V3A, cnt: IA, pid: IA, x2: V3A, v2: V3A, xa2: V3A, cnt2: IA,
                  pid2: IA, cid: IA, perm: IA, order: IA, act: IA, xb: V3A, nb: IA2, nnb: IA, lam: FA2,
                  count: IA, start: IA, cursor: IA, gout: FA, bsum: IA, n: ti.i32, radius: ti.f64, sleep_steps: ti.i32,
                  everyone: ti.i32, resort: ti.i32, ser: ti.template(),
                  light: ti.template(), par: ti.template()) -> ti.math.ivec3:
    """:func:`_rebuild` alone; returns ``(na, largest neighbour count, positions finite)``."""
    na, k, finite = _rebuild(x, p, q, v, xa, cnt, pid, x2, v2, xa2, cnt2, pid2, cid, perm, order, act, xb,
                             nb, nnb, lam, count, start, cursor, gout, bsum, n, radius, sleep_steps, everyone,
                             resort, ser, light, par)
    return ti.math.ivec3(na, k, finite)


# ----------------------------------------------------------------------------------------------
# read-out


@ti.kernel
def surface_heights(x: V3A, n: ti.i32, r: ti.f32, h: FA2, ox: ti.f32, oy: ti.f32, res: ti.f32):
    """Top-surface height map: per cell the highest particle top ``z + r`` (m), 0 where empty."""
    for a, b in h:
        h[a, b] = 0.0
    for i in range(n):
        a = ti.cast(ti.floor((x[i].x - ox) / res), ti.i32)
        b = ti.cast(ti.floor((x[i].y - oy) / res), ti.i32)
        if a >= 0 and b >= 0 and a < h.shape[0] and b < h.shape[1]:
            ti.atomic_max(h[a, b], x[i].z + r)


@ti.kernel
def max_overlap(x: V3A, nb: IA2, nnb: IA, n: ti.i32, d: ti.f32, out: FA):
    """``out[0]``: the largest particle-particle overlap ``d - |x_i - x_j|`` (m); ``out[1]`` the
    largest penetration into the table."""
    out[0] = 0.0
    out[1] = 0.0
    for i in range(n):
        m = 0.0
        for s in range(nnb[i]):
            m = ti.max(m, d - (x[i] - x[nb[i, s]]).norm())
        if m > out[0]:
            ti.atomic_max(out[0], m)
        if 0.5 * d - x[i].z > out[1]:
            ti.atomic_max(out[1], 0.5 * d - x[i].z)


@ti.func
def _substep(x: ti.template(), p: ti.template(), q: ti.template(), v: ti.template(), xb: ti.template(),
             xa: ti.template(), cnt: ti.template(), pid: ti.template(), x2: ti.template(), v2: ti.template(),
             xa2: ti.template(), cnt2: ti.template(), pid2: ti.template(), cid: ti.template(), perm: ti.template(),
             order: ti.template(), act: ti.template(), flag: ti.template(), nb: ti.template(), nnb: ti.template(),
             wsh: ti.template(), lam: ti.template(), lams: ti.template(), count: ti.template(), start: ti.template(),
             cursor: ti.template(), prm: ti.template(), out: ti.template(), gout: ti.template(), bsum: ti.template(),
             res: ti.template(), n: ti.i32, na_old: ti.i32, rebuild: ti.i32, resort: ti.i32, radius: ti.f64,
             sleep_steps: ti.i32, prestab: ti.template(), iters: ti.template(), deep: ti.template(), dt: ti.f32,
             g: ti.f32, vcap: ti.f32, damp: ti.f32, v_sleep: ti.f32, ser: ti.template(), light: ti.template(),
             par: ti.template(), deep_all: ti.template(), rolled: ti.template()) -> ti.i32:
    """The body of :func:`substep` (and of each substep of :func:`substeps`); returns the active
    count after it."""
    # without a rebuild, _rebuild gets no particles and does nothing (its loops have empty ranges):
    # one compiled kernel for both cases, which halves the compile time of a process's first substeps
    # (an empty parallel loop still costs its dispatch, ~50 us on the CPU, only in parallel mode)
    na_new, kmax, finite = _rebuild(x, p, q, v, xa, cnt, pid, x2, v2, xa2, cnt2, pid2, cid, perm, order, act, xb,
                                    nb, nnb, lam, count, start, cursor, gout, bsum, n * rebuild, radius,
                                    sleep_steps, 0, resort, ser, light, par)
    na = na_old
    if rebuild == 1:
        na = na_new
    if ti.static(prestab == 0):
        _contact_shares(x, cnt, nb, nnb, wsh, act, na, prm, sleep_steps, ser)
    for it in ti.static(range(prestab)):
        _snapshot(x, q, act, na, light)
        _prestabilise(x, p, q, cnt, nb, nnb, wsh, lams, act, na, prm, sleep_steps, ser, it == 0)
    if ti.static(rolled):  # a loop, not ``iters`` copies: the multi-step kernel compiles much faster
        for _ in range(iters):
            _snapshot(p, q, act, na, light)
            _solve_contacts(x, p, q, cnt, nb, nnb, wsh, lam, lams, act, na, prm, sleep_steps, ser)
    else:
        for _ in ti.static(range(iters)):
            _snapshot(p, q, act, na, light)
            _solve_contacts(x, p, q, cnt, nb, nnb, wsh, lam, lams, act, na, prm, sleep_steps, ser)
    _snapshot(p, q, act, na, light)
    _friction_pass(x, p, q, cnt, nb, nnb, wsh, lam, lams, flag, act, na, prm, sleep_steps, ser)
    if ti.static(rolled):  # one copy of the overlap pass in a loop (as the contact iterations)
        for kd in range(deep):
            _snapshot(p, q, act, na, light)
            if kd == 0:  # ``cid`` is scratch outside the rebuild: the overlap passes' marks
                for kk in range(na):
                    cid[act[kk]] = 0
            k_pass = kd + 1
            if ti.static(deep_all):
                k_pass = 0
            _deep_overlap_pass(x, p, q, cnt, nb, nnb, wsh, lams, cid, act, na, prm, sleep_steps, ser, k_pass)
    else:
        for kd in ti.static(range(deep)):
            _snapshot(p, q, act, na, light)
            if ti.static(kd == 0):  # ``cid`` is scratch outside the rebuild: the overlap passes' marks
                ti.loop_config(serialize=light)
                for kk in range(na):
                    cid[act[kk]] = 0
            _deep_overlap_pass(x, p, q, cnt, nb, nnb, wsh, lams, cid, act, na, prm, sleep_steps, ser,
                               ti.static(0 if deep_all else kd + 1))
    _update(x, p, v, xb, xa, cnt, flag, nb, nnb, act, na, n, dt, vcap, damp, v_sleep, sleep_steps, prm, out, ser)
    moved = _predict(x, p, v, xb, cnt, act, na, dt, g, sleep_steps, light)
    for a in ti.static(range(5)):
        res[a] = out[a]
    res[5] = moved
    res[6] = ti.cast(na, ti.f32)
    res[7] = ti.cast(kmax, ti.f32)
    res[8] = ti.cast(finite, ti.f32)
    return na


@ti.kernel
def substep(x: V3A, p: V3A, q: V3A, v: V3A, xb: V3A, xa: V3A, cnt: IA, pid: IA, x2: V3A, v2: V3A, xa2: V3A,
            cnt2: IA, pid2: IA, cid: IA, perm: IA, order: IA, act: IA, flag: IA, nb: IA2, nnb: IA,
            wsh: FA2, lam: FA2, lams: FA2, count: IA, start: IA, cursor: IA, prm: FA, out: FA, gout: FA,
            bsum: IA, res: FA, n: ti.i32, na_old: ti.i32, rebuild: ti.i32, resort: ti.i32, radius: ti.f64,
            sleep_steps: ti.i32, prestab: ti.template(), iters: ti.template(), deep: ti.template(), dt: ti.f32,
            g: ti.f32, vcap: ti.f32,
            damp: ti.f32, v_sleep: ti.f32, ser: ti.template(), light: ti.template(), par: ti.template(),
            deep_all: ti.template()):
    """One substep after the prediction, fused into one launch (Taichi's per-launch cost, ~0.2 ms
    from Python, and its ~50 us per parallel loop are paid once, or not at all with serial loops):
    the neighbour-list rebuild (with ``rebuild = 1``, see :func:`_rebuild`), shares,
    pre-stabilisation, contact iterations, friction, deep-overlap bound, velocity update, and
    the prediction of the next substep (Macklin et al. 2014, Alg. 1, lines 1-3, moved to the end
    of the substep before so the rebuild check needs no launch of its own).

    Every pass is a Jacobi pass: it reads neighbours from a snapshot ``q`` taken before it and
    writes only its own particle, so the result depends neither on the particle order nor on the
    number of threads (bit-identical serial and on 2 CPU threads, tested). In-place (Gauss-Seidel)
    sweeps, tried first, drifted piles towards the start of the order and raced on several threads.

    Writes to ``res`` (on the CPU a NumPy array, read in place: returning a 16-vector cost ~90 us
    per launch) ``out[0:5]`` of :func:`_update`, then 5 the largest distance of a predicted
    position from its place at the last build, 6 the active count, 7 the largest neighbour count
    of the rebuild (0 without one), 8 positions finite at the rebuild (1 without one)."""
    _substep(x, p, q, v, xb, xa, cnt, pid, x2, v2, xa2, cnt2, pid2, cid, perm, order, act, flag, nb, nnb, wsh, lam,
             lams, count, start, cursor, prm, out, gout, bsum, res, n, na_old, rebuild, resort, radius, sleep_steps,
             prestab, iters, deep, dt, g, vcap, damp, v_sleep, ser, light, par, deep_all, False)


DA = ti.types.ndarray(dtype=ti.f64, ndim=1)


@ti.kernel
def substeps(x: V3A, p: V3A, q: V3A, v: V3A, xb: V3A, xa: V3A, cnt: IA, pid: IA, x2: V3A, v2: V3A, xa2: V3A,
             cnt2: IA, pid2: IA, cid: IA, perm: IA, order: IA, act: IA, flag: IA, nb: IA2, nnb: IA,
             wsh: FA2, lam: FA2, lams: FA2, count: IA, start: IA, cursor: IA, prm: FA, out: FA, gout: FA,
             bsum: IA, res: FA, tool: FA2, ictl: IA, fctl: DA, radius: ti.f64, sleep_steps: ti.i32,
             prestab: ti.template(), iters: ti.template(), deep: ti.template(), dt: ti.f32, g: ti.f32, vcap: ti.f32,
             damp: ti.f32, v_sleep: ti.f32, deep_all: ti.template()):
    """Up to ``ictl[0]`` substeps in one launch, every loop serial (the CPU's mode for fewer
    awake grains than the solver's parallel threshold): each substep is exactly :func:`substep`
    with the decisions the host makes between launches taken here instead, in the same
    arithmetic, so a run gives the same bits as one launch per substep (tested):

    * rebuild when forced (first substep only), when grains woke in the last substep, or when
      ``moved + 0.1 r > 0.5 skin r`` (in double precision, as on the host); re-sort the arrays on
      every ``ictl[3]``-th rebuild counted from ``ictl[2]``;
    * with ``ictl[4] = 1`` the spatula's pose of substep ``s`` is row ``s`` of ``tool``: its pose
      now (x, y, z, cos yaw, sin yaw), at the substep's start (the same five) and the most it
      pushes a grain per iteration (``prm`` S[6:16] and T[9]);
    * stop early after a failed rebuild (non-finite positions or more than ``MAX_NEIGHBOURS``
      neighbours: 3), escaped or non-finite grains (2), at rest (1: with ``ictl[5] = c > 0``, at
      every ``c``-th substep counted from ``-ictl[7]``, when no grain is awake or the fastest moves
      slower than ``fctl[2]`` m/s), or once ``ictl[6]`` grains or more are active (4: the host
      then goes on in the parallel mode).

    Inputs ``ictl``: 0 substeps, 1 forced rebuild, 2 rebuilds so far, 3 re-sort period, 4 tool
    rows, 5 rest-test period, 6 active limit, 7 substeps of the rest test already done, 9 n,
    10 active count; ``fctl``: 0 ``0.1 r``, 1 ``0.5 skin r``, 2 rest speed, 3 last ``moved``,
    4 grains woken in the last substep. Outputs: ``ictl[8]`` substeps done, ``ictl[11]`` stop
    code, 12 rebuilds done, 13 active count, 14 largest neighbour count of the last rebuild,
    15 its positions finite; ``fctl[5]`` the largest ``max_speed`` over the substeps; ``res`` as
    after :func:`substep` (the last substep's)."""
    nsteps = ictl[0]
    force = ictl[1]
    n = ictl[9]
    na = ictl[10]
    woke = fctl[4]
    moved = fctl[3]
    vmax = ti.cast(0.0, ti.f32)
    done, stop, nreb, kmax, finite = 0, 0, 0, ictl[14], ictl[15]
    ti.loop_config(serialize=True)
    for s in range(nsteps):
        rebuild = 0
        if force == 1 or woke > 0.0 or moved + fctl[0] > fctl[1]:
            rebuild = 1
        resort = 0
        if rebuild == 1 and (ictl[2] + nreb) % ictl[3] == 0:
            resort = 1
        if ictl[4] == 1:
            for a in ti.static(range(10)):
                prm[16 + 6 + a] = tool[s, a]
            prm[32 + 9] = tool[s, 10]
        na_after = _substep(x, p, q, v, xb, xa, cnt, pid, x2, v2, xa2, cnt2, pid2, cid, perm, order, act, flag, nb,
                            nnb, wsh, lam, lams, count, start, cursor, prm, out, gout, bsum, res, n, na, rebuild,
                            resort, radius, sleep_steps, prestab, iters, deep, dt, g, vcap, damp, v_sleep, True, True,
                            0, deep_all, True)
        done += 1
        force = 0
        woke = ti.cast(res[4], ti.f64)
        moved = ti.cast(res[5], ti.f64)
        vmax = ti.max(vmax, res[0])
        if rebuild == 1:
            nreb += 1
            na = na_after
            kmax = ti.cast(res[7], ti.i32)
            finite = ti.cast(res[8], ti.i32)
            if finite == 0 or kmax > MAX_NEIGHBOURS:
                stop = 3
                break
        if res[2] > 0.0:
            stop = 2
            break
        if ictl[5] > 0 and (done + ictl[7]) % ictl[5] == 0 and (res[3] == 0.0 or ti.cast(res[0], ti.f64) < fctl[2]):
            stop = 1
            break
        if na >= ictl[6]:
            stop = 4
            break
    ictl[8] = done
    ictl[11] = stop
    ictl[12] = nreb
    ictl[13] = na
    ictl[14] = kmax
    ictl[15] = finite
    fctl[5] = ti.cast(vmax, ti.f64)


# ----------------------------------------------------------------------------------------------
# state export / import (checkpoints, the pile cache): one launch instead of one per array


@ti.kernel
def export_state(x: V3A, p: V3A, v: V3A, xb: V3A, xa: V3A, q: V3A, cnt: IA, pid: IA, flag: IA, nnb: IA, act: IA,
                 nb: IA2, lam: FA2, wsh: FA2, lams: FA2, fv: ti.types.ndarray(dtype=ti.f32, ndim=3), iv: IA2,
                 nbw: IA2, lamw: FA2, wshw: FA2, lamsw: FA2, n: ti.i32, width: ti.i32, to_arrays: ti.i32):
    """Copy the solver's state arrays (rows ``0:n``; the per-contact ones' first ``width`` columns)
    into NumPy buffers (``to_arrays = 1``) or back (``0``): ``fv[i]`` = x, p, v, xb, xa, q;
    ``iv[i]`` = cnt, pid, flag, nnb, act; ``nbw``, ``lamw``, ``wshw``, ``lamsw``."""
    for i in range(n):
        if to_arrays == 1:
            for a in ti.static(range(3)):
                fv[i, 0, a], fv[i, 1, a], fv[i, 2, a] = x[i][a], p[i][a], v[i][a]
                fv[i, 3, a], fv[i, 4, a], fv[i, 5, a] = xb[i][a], xa[i][a], q[i][a]
            iv[i, 0], iv[i, 1], iv[i, 2], iv[i, 3], iv[i, 4] = cnt[i], pid[i], flag[i], nnb[i], act[i]
            for s in range(width):
                nbw[i, s], lamw[i, s], wshw[i, s] = nb[i, s], lam[i, s], wsh[i, s]
            for k in ti.static(range(N_SHAPES)):
                lamsw[i, k] = lams[i, k]
        else:
            x[i] = vec3(fv[i, 0, 0], fv[i, 0, 1], fv[i, 0, 2])
            p[i] = vec3(fv[i, 1, 0], fv[i, 1, 1], fv[i, 1, 2])
            v[i] = vec3(fv[i, 2, 0], fv[i, 2, 1], fv[i, 2, 2])
            xb[i] = vec3(fv[i, 3, 0], fv[i, 3, 1], fv[i, 3, 2])
            xa[i] = vec3(fv[i, 4, 0], fv[i, 4, 1], fv[i, 4, 2])
            q[i] = vec3(fv[i, 5, 0], fv[i, 5, 1], fv[i, 5, 2])
            cnt[i], pid[i], flag[i], nnb[i], act[i] = iv[i, 0], iv[i, 1], iv[i, 2], iv[i, 3], iv[i, 4]
            for s in range(width):
                nb[i, s], lam[i, s], wsh[i, s] = nbw[i, s], lamw[i, s], wshw[i, s]
            for k in ti.static(range(N_SHAPES)):
                lams[i, k] = lamsw[i, k]
