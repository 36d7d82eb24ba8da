//! The portable (non-AVX-512) kernels, forced with RSNET_NO_AVX512, against the goldens:
//! the path machines without AVX-512 take.

use rsnet::cpu::{CpuNet, Workspace};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};
use safetensors::SafeTensors;

#[test]
fn portable_kernels_match_pytorch() {
    // Must be set before the first kernel call of this process (the choice is cached).
    std::env::set_var("RSNET_NO_AVX512", "1");
    assert!(!rsnet::cpu::gemm::has_avx512());
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/golden_64.safetensors"
    ))
    .unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let get = |n: &str| bytemuck::pod_collect_to_vec::<u8, f32>(st.tensor(n).unwrap().data());
    let p = Params::seeded(
        1234,
        64,
        HeadSpec {
            terrain: Some(4),
            friction: true,
        },
    )
    .unwrap();
    let out =
        CpuNet::new(&Folded::new(&p)).forward(&mut Workspace::default(), &get("input"), 2, None);
    for (name, got) in [
        ("spectrum", out.spectrum),
        ("terrain_probs", out.terrain_probs.unwrap()),
        ("friction", out.friction.unwrap()),
    ] {
        let want = get(name);
        let m = want.iter().fold(0f32, |a, b| a.max(b.abs()));
        let e = got
            .iter()
            .zip(&want)
            .fold(0f32, |a, (x, y)| a.max((x - y).abs()));
        assert!(e <= 1e-4 * m, "{name}: {e} > 1e-4 × {m}");
    }
}
