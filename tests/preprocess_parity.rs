//! Preprocessing against torchvision (PIL bilinear with antialias, then normalisation).

use rsnet::preprocess::{load_image, to_input};
use safetensors::SafeTensors;
use std::path::Path;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn resize_and_normalise_match_torchvision() {
    let bytes = std::fs::read(data("golden_preprocess.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    for (png, key) in [
        ("preprocess_src.png", "down64"),
        ("preprocess_small_src.png", "up64"),
    ] {
        let img = load_image(&data(png)).unwrap();
        let mut got = Vec::new();
        to_input(&img, 64, &mut got);
        let want: Vec<f32> = bytemuck::pod_collect_to_vec(st.tensor(key).unwrap().data());
        assert_eq!(got.len(), want.len());
        let max = got
            .iter()
            .zip(&want)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        let exact = got
            .iter()
            .zip(&want)
            .filter(|(a, b)| (*a - *b).abs() < 1e-6)
            .count();
        eprintln!("{key}: max err {max:.2e}, exact {exact}/{}", got.len());
        // One 8-bit step is 2/255 after normalisation; PIL's fixed point is reproduced exactly.
        assert!(max < 1e-6, "{key}: max error {max}");
    }
}
