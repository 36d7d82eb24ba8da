// Shared by the MPPI kernels (prepended to each): the uniform block and the stats block
// (mirrored field for field by GpuParams in src/planner/config.rs and MppiStats in
// src/planner/gpu.rs; a unit test compares names, offsets and sizes through naga).

struct Params {
    samples: u32,
    horizon: u32,
    seed: u32,
    cycle: u32,
    smooth_mode: u32,
    map_w: u32,
    map_h: u32,
    shift: u32,
    dt: f32,
    v_max: f32,
    w_max: f32,
    inv_lambda: f32,
    sigma_v: f32,
    sigma_w: f32,
    inv_res: f32,
    origin_x: f32,
    origin_y: f32,
    x0: f32,
    y0: f32,
    th0: f32,
    gx: f32,
    gy: f32,
    a_prev_v: f32,
    a_prev_w: f32,
    w_goal: f32,
    w_terminal: f32,
    w_smooth: f32,
    v_min: f32,
    dv_max: f32,
    dw_max: f32,
    w_forward: f32,
    w_twirl: f32,
    w_heading: f32,
    goal_cos: f32,
    goal_sin: f32,
    heading_radius: f32,
    goal_tol: f32,
    w_stop: f32,
    w_path_follow: f32,
    w_path_align: f32,
    path_stride: u32,
    path_cap: f32,
    _pad2: f32,
    _pad3: f32,
}

@group(0) @binding(0) var<uniform> P: Params;

// What the weights kernel finds and the update kernel and the host read. The best sample's
// index is a u32 (as float bits, indices below 2^23 would be subnormal floats, which GPUs
// may flush to zero).
struct Stats {
    min_cost: f32,
    best: u32,
    weight_sum: f32,
    _pad: u32,
}

// Layout of the `out` buffer the host reads back: [0, 2T) the new control sequence
// (t*2 + channel), then [2T, 4T) the best sample's actions.
