// One invocation per sample k: draws its noise, integrates it into the command (Smooth MPPI)
// or adds it (vanilla), clamps, rolls the unicycle out over T steps and sums the cost.
// Mirrors `rollout_block_impl` in src/planner/cpu.rs operation for operation.

@group(0) @binding(1) var<storage, read> nominal: array<f32>;      // [t*2 + ch]
@group(0) @binding(2) var<storage, read> map_cells: array<u32>;    // u8 costs, 4 per word
@group(0) @binding(3) var<storage, read> lut: array<f32, 512>;     // PlannerConfig::cell_cost_table
@group(0) @binding(4) var<storage, read_write> actions: array<f32>;// [(ch*T + t)*K + k]
@group(0) @binding(5) var<storage, read_write> costs: array<f32>;  // [k]
@group(0) @binding(6) var<storage, read> path_field: array<f32>;   // [cell*4 + j], PathField

const PI: f32 = 3.14159265358979;
const HALF_PI: f32 = 1.57079632679490;
const TAU: f32 = 6.28318530717959;
const INV_TAU: f32 = 0.159154943091895;
const LN2: f32 = 0.693147180559945;
const SQRT2: f32 = 1.41421356237310;

fn mix32(x0: u32) -> u32 {
    var x = x0;
    x = x ^ (x >> 16u);
    x = x * 0x7feb352du;
    x = x ^ (x >> 15u);
    x = x * 0x846ca68bu;
    x = x ^ (x >> 16u);
    return x;
}

// dynamics::sincos: reduction to [-π, π), then sincos_pi. Returns (sin, cos).
fn sincos_poly(x: f32) -> vec2<f32> {
    let k = floor(x * INV_TAU + 0.5);
    return sincos_pi(x - k * TAU);
}

// dynamics::sincos_small: |d| <= MAX_STEP_TURN (checked on the host).
fn sincos_small(d: f32) -> vec2<f32> {
    let d2 = d * d;
    let s = d * (1.0 + d2 * (-1.6666667e-1 + d2 * (8.3333333e-3 + d2 * (-1.984127e-4))));
    let c = 1.0 + d2 * (-0.5 + d2 * (4.1666668e-2 + d2 * (-1.3888889e-3 + d2 * 2.4801587e-5)));
    return vec2<f32>(s, c);
}

// dynamics::sincos_pi: fold to [-π/2, π/2], Taylor polynomials. Returns (sin, cos).
fn sincos_pi(r: f32) -> vec2<f32> {
    let hi = r > HALF_PI;
    let lo = r < -HALF_PI;
    let rf = select(select(r, -PI - r, lo), PI - r, hi);
    let sgn = select(1.0, -1.0, hi || lo);
    let r2 = rf * rf;
    let s = rf * (1.0 + r2 * (-1.6666667e-1 + r2 * (8.3333333e-3 + r2 * (-1.984127e-4
        + r2 * (2.755732e-6 + r2 * (-2.5052108e-8))))));
    let c = 1.0 + r2 * (-0.5 + r2 * (4.1666668e-2 + r2 * (-1.3888889e-3
        + r2 * (2.4801587e-5 + r2 * (-2.755732e-7 + r2 * 2.0876757e-9)))));
    return vec2<f32>(s, sgn * c);
}

// noise::ln_poly.
fn ln_poly(x: f32) -> f32 {
    let bits = bitcast<u32>(x);
    var e = i32((bits >> 23u) & 0xffu) - 127;
    var m = bitcast<f32>((bits & 0x007fffffu) | 0x3f800000u);
    let big = m > SQRT2;
    m = select(m, m * 0.5, big);
    e = select(e, e + 1, big);
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let lm = 2.0 * s * (1.0 + s2 * (0.33333334 + s2 * (0.2 + s2 * 0.14285715)));
    return f32(e) * LN2 + lm;
}

// noise::normal_pair: Box–Muller from hash4(seed, cycle, k, 2t) and hash4(…, 2t + 1).
fn normal_pair(prefix: u32, t: u32) -> vec2<f32> {
    let h1 = mix32(prefix ^ (2u * t));
    let h2 = mix32(prefix ^ (2u * t + 1u));
    let u1 = (f32(i32(h1 >> 8u)) + 1.0) * (1.0 / 16777216.0);
    let u2 = f32(i32(h2 >> 8u)) * (1.0 / 16777216.0);
    let r = sqrt(-2.0 * ln_poly(u1));
    let sc = sincos_pi(TAU * u2 - PI);
    return vec2<f32>(r * sc.y, r * sc.x);
}

fn cell_at(idx: u32) -> u32 {
    return (map_cells[idx >> 2u] >> ((idx & 3u) * 8u)) & 0xffu;
}

// The cost terms, one function each (Nav2's critics without the plugins), mirrored by the
// functions of the same names in src/planner/cost.rs. A step's cost is added in this order:
// smoothness, goal (until arrival), the critics (prefer-forward + twirling + stop-at-goal,
// + goal heading with a goal yaw), then (terrain + lethal/unknown); the terminal goal term
// once at the end, unless the rollout arrived.

// Smoothness: w_smooth·‖a_t − a_{t−1}‖² of the action change (dv, dω).
fn smoothness_cost(dv: f32, dw: f32) -> f32 {
    return P.w_smooth * (dv * dv + dw * dw);
}

// Goal (running): w_goal per metre of distance to the goal per second.
fn goal_cost(d: f32) -> f32 {
    return P.w_goal * d * P.dt;
}

// Goal (terminal): w_terminal per metre of distance left at the end of the horizon.
fn terminal_cost(d: f32) -> f32 {
    return P.w_terminal * d;
}

// Terrain: the cell's cost per metre (w_terrain·c/252 for c ≤ 252) times the metres driven.
fn terrain_cost(cell: u32, dist: f32) -> f32 {
    return lut[cell] * dist;
}

// Lethal/unknown: a per-step cost for inscribed, lethal (and off-map) or unknown cells.
fn lethal_unknown_cost(cell: u32) -> f32 {
    return lut[256u + cell];
}

// Prefer-forward: w_forward per metre driven backwards.
fn prefer_forward_cost(v: f32) -> f32 {
    return P.w_forward * (max(0.0 - v, 0.0) * P.dt);
}

// Twirling: w_twirl per radian turned.
fn twirling_cost(w: f32) -> f32 {
    return P.w_twirl * (abs(w) * P.dt);
}

// Goal heading: within heading_radius of the goal, w_heading per second of 1 − cos(θ − θ_goal).
fn goal_heading_cost(d: f32, sn: f32, cs: f32) -> f32 {
    let near = select(0.0, 1.0, d < P.heading_radius);
    return P.w_heading * near * ((1.0 - (cs * P.goal_cos + sn * P.goal_sin)) * P.dt);
}

// The stop-at-goal latch: 1 from the first step within the goal tolerance on.
fn arrival(arrived: f32, d: f32) -> f32 {
    return max(arrived, select(0.0, 1.0, d < P.goal_tol));
}

// A goal term while the rollout has not arrived, nothing after.
fn until_arrived(cost: f32, arrived: f32) -> f32 {
    return cost * (1.0 - arrived);
}

// Stop at the goal: after arrival, w_stop per metre driven and per radian turned.
fn stop_at_goal_cost(arrived: f32, v: f32, w: f32) -> f32 {
    return arrived * (P.w_stop * ((abs(v) + abs(w)) * P.dt));
}

// Path follow (terminal): w_path_follow per metre of the global path's cost-to-go.
fn path_follow_cost(ctg: f32) -> f32 {
    return P.w_path_follow * ctg;
}

// Path align: w_path_align per second of 1 − cos between the heading and the path's
// direction (dx, dy), over the span one check stands for.
fn path_align_cost(sn: f32, cs: f32, dx: f32, dy: f32, span: f32) -> f32 {
    return P.w_path_align * ((1.0 - (cs * dx + sn * dy)) * span);
}

// The critics a step adds after the goal term (cost::step_critics).
fn step_critics(arrived: f32, v: f32, w: f32, d: f32, sn: f32, cs: f32) -> f32 {
    var c = prefer_forward_cost(v) + twirling_cost(w) + stop_at_goal_cost(arrived, v, w);
    if (P.w_heading != 0.0) {
        c = c + goal_heading_cost(d, sn, cs);
    }
    return c;
}

@compute @workgroup_size(64)
fn mppi_rollout(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    // No barriers in this kernel, so the early return is safe.
    if (k >= P.samples) {
        return;
    }
    let T = P.horizon;
    let K = P.samples;
    let prefix = mix32(mix32(mix32(P.seed ^ 0x9e3779b9u) ^ P.cycle) ^ k);
    // Sample 0 is the noise-free nominal sequence.
    let scale = select(1.0, 0.0, k == 0u);
    let sv = scale * P.sigma_v;
    let sw = scale * P.sigma_w;
    var x = P.x0;
    var y = P.y0;
    let sc0 = sincos_poly(P.th0);
    var sn = sc0.x;
    var cs = sc0.y;
    var pv = P.a_prev_v;
    var pw = P.a_prev_w;
    var c = 0.0;
    var d = 0.0;
    var arrived = 0.0;
    // The last step's cell (the path-follow term's) and the path-align counter.
    var last_inside = false;
    var last_idx = 0u;
    var since = 0u;
    var nprev_v = P.a_prev_v;
    var nprev_w = P.a_prev_w;
    let fw = f32(P.map_w);
    let fh = f32(P.map_h);
    let dt = P.dt;
    for (var t = 0u; t < T; t = t + 1u) {
        let nv = nominal[2u * t];
        let nw = nominal[2u * t + 1u];
        let dnv = nv - nprev_v;
        let dnw = nw - nprev_w;
        nprev_v = nv;
        nprev_w = nw;
        let z = normal_pair(prefix, t);
        let ev = sv * z.x;
        let ew = sw * z.y;
        var v: f32;
        var w: f32;
        if (P.smooth_mode != 0u) {
            v = pv + dnv + dt * ev;
            w = pw + dnw + dt * ew;
        } else {
            v = nv + ev;
            w = nw + ew;
        }
        // The acceleration limits around the last action, then the speed limits.
        v = clamp(clamp(v, pv - P.dv_max, pv + P.dv_max), P.v_min, P.v_max);
        w = clamp(clamp(w, pw - P.dw_max, pw + P.dw_max), -P.w_max, P.w_max);
        actions[t * K + k] = v;
        actions[(T + t) * K + k] = w;
        let dv = v - pv;
        let dw = w - pw;
        c = c + smoothness_cost(dv, dw);
        pv = v;
        pw = w;
        // Translate, then rotate (sin θ, cos θ) by ω·dt (dynamics::step).
        x = x + v * cs * dt;
        y = y + v * sn * dt;
        let r = sincos_small(w * dt);
        let ns = sn * r.y + cs * r.x;
        cs = cs * r.y - sn * r.x;
        sn = ns;
        let dx = x - P.gx;
        let dy = y - P.gy;
        d = sqrt(dx * dx + dy * dy);
        arrived = arrival(arrived, d);
        c = c + until_arrived(goal_cost(d), arrived);
        c = c + step_critics(arrived, v, w, d, sn, cs);
        let fx = floor((x - P.origin_x) * P.inv_res);
        let fy = floor((y - P.origin_y) * P.inv_res);
        let inside = fx >= 0.0 && fy >= 0.0 && fx < fw && fy < fh;
        var cell = 254u; // off the map is lethal
        var idx = 0u;
        if (inside) {
            idx = u32(i32(fy)) * P.map_w + u32(i32(fx));
            cell = cell_at(idx);
        }
        let dist = abs(v) * dt;
        c = c + (terrain_cost(cell, dist) + lethal_unknown_cost(cell));
        if (P.w_path_align != 0.0) {
            since = since + 1u;
            if (since == P.path_stride) {
                since = 0u;
                var pdx = 0.0;
                var pdy = 0.0;
                if (inside) {
                    pdx = path_field[4u * idx + 1u];
                    pdy = path_field[4u * idx + 2u];
                }
                let span = f32(P.path_stride) * dt;
                c = c + until_arrived(path_align_cost(sn, cs, pdx, pdy, span), arrived);
            }
        }
        last_inside = inside;
        last_idx = idx;
    }
    var total = c + until_arrived(terminal_cost(d), arrived);
    if (P.w_path_follow != 0.0) {
        var ctg = P.path_cap;
        if (last_inside) {
            ctg = path_field[4u * last_idx];
        }
        total = total + until_arrived(path_follow_cost(ctg), arrived);
    }
    costs[k] = total;
}
