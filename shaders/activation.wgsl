// Activation functions shared by the GEMM/GEMV epilogues (prepended to conv.wgsl, fc.wgsl and
// softmax.wgsl by the host; never a separate pass over memory).
//
// act codes: 0 = identity, 1 = ReLU, 2 = GELU (exact erf form, PyTorch's default).

// erf by Abramowitz & Stegun 7.1.26 (|error| <= 1.5e-7): WGSL has no erf builtin.
fn erf_as(x: f32) -> f32 {
    let a = abs(x);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t
        + 0.254829592) * t;
    let y = 1.0 - poly * exp(-a * a);
    return select(y, -y, x < 0.0);
}

fn gelu_erf(x: f32) -> f32 {
    return 0.5 * x * (1.0 + erf_as(x * 0.70710678118654752));
}

fn apply_act(x: f32, act: u32) -> f32 {
    if (act == 1u) {
        return max(x, 0.0);
    }
    if (act == 2u) {
        return gelu_erf(x);
    }
    return x;
}
