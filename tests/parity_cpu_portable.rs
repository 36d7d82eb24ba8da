//! The portable (non-AVX-512) kernels, forced with RSNET_NO_AVX512, against the goldens:
//! the path machines without AVX-512 take.

mod common;

use common::{check, golden_bytes, tensor};
use rsnet::cpu::{CpuNet, Workspace};
use rsnet::model::fold::Folded;
use safetensors::SafeTensors;

#[test]
fn portable_kernels_match_pytorch() {
    // Must be set before the first kernel call of this process (the choice is cached).
    std::env::set_var("RSNET_NO_AVX512", "1");
    assert!(!rsnet::cpu::gemm::has_avx512());
    let bytes = golden_bytes("golden_64.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = common::golden64_params();
    let out = CpuNet::new(&Folded::new(&p)).forward(
        &mut Workspace::default(),
        &tensor(&st, "input"),
        2,
        None,
    );
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"), 1e-4);
    check(
        "terrain_probs",
        &out.terrain_probs.unwrap(),
        &tensor(&st, "terrain_probs"),
        1e-4,
    );
    check(
        "friction",
        &out.friction.unwrap(),
        &tensor(&st, "friction"),
        1e-4,
    );
}
