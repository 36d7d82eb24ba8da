//! The whole network on the AVX-512 BF16 kernel (`vdpbf16ps`), forced with
//! `RSNET_BF16_KERNEL=avx512bf16` on a CPU that has AMX too: the fallback runs the same
//! layers (bottleneck in bf16 read in place, the direct path to the spectrum at f32
//! accuracy) at the bf16 path's accuracy, the 224² golden within the bound AMX is held to.
//! On a CPU without AVX-512 BF16 the test says it was not run.

mod common;

use common::{check, golden_bytes, tensor};
use rsnet::cpu::{Bf16Kernel, CpuNet, Precision, Workspace};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};
use safetensors::SafeTensors;

#[test]
fn avx512_bf16_network_matches_pytorch_at_224() {
    // Before any kernel is detected (this test binary runs this one test).
    std::env::set_var("RSNET_BF16_KERNEL", "avx512bf16");
    if !Bf16Kernel::Avx512Bf16.available() {
        eprintln!("NOT RUN: this CPU has no AVX-512 BF16");
        return;
    }
    assert_eq!(Bf16Kernel::detect(), Some(Bf16Kernel::Avx512Bf16));
    let bytes = golden_bytes("golden_224.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    let net = CpuNet::with_precision(&Folded::new(&p), Precision::Bf16).unwrap();
    let out = net.forward(&mut Workspace::default(), &tensor(&st, "input"), 1, None);
    // The bound of tests/bf16_network.rs (SPECTRUM_TOL; measured 7.8e-3 on AVX-512 BF16).
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"), 1e-2);
}
