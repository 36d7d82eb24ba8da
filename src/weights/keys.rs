//! Key normalisation: the spellings checkpoints use for the reference layout's names.

/// Maps a checkpoint key to its reference name: strips wrapper prefixes (`module.`,
/// `model.`, as DataParallel and Lightning write them), maps `backbone.features.` (a whole
/// torchvision DenseNet as backbone) to `backbone.`, and old torchvision's `norm.1`-style
/// names inside dense layers to `norm1`.
pub fn normalise(key: &str) -> String {
    let mut k = key;
    loop {
        if let Some(r) = k.strip_prefix("module.") {
            k = r;
        } else if let Some(r) = k.strip_prefix("model.") {
            k = r;
        } else {
            break;
        }
    }
    let mut k = k.to_string();
    if let Some(r) = k.strip_prefix("backbone.features.") {
        k = format!("backbone.{r}");
    }
    for (old, new) in [
        (".norm.1.", ".norm1."),
        (".norm.2.", ".norm2."),
        (".conv.1.", ".conv1."),
        (".conv.2.", ".conv2."),
    ] {
        if k.contains(".denselayer") {
            k = k.replace(old, new);
        }
    }
    k
}

#[cfg(test)]
mod tests {
    use super::normalise;

    #[test]
    fn spellings_map_to_reference_names() {
        assert_eq!(
            normalise("module.backbone.conv0.weight"),
            "backbone.conv0.weight"
        );
        assert_eq!(normalise("model.module.fc1.bias"), "fc1.bias");
        assert_eq!(
            normalise("backbone.features.norm0.running_var"),
            "backbone.norm0.running_var"
        );
        assert_eq!(
            normalise("backbone.denseblock1.denselayer2.norm.1.weight"),
            "backbone.denseblock1.denselayer2.norm1.weight"
        );
        assert_eq!(
            normalise("backbone.transition1.norm.weight"),
            "backbone.transition1.norm.weight"
        );
    }
}
