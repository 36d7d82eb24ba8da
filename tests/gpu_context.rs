mod common;

use rsnet::gpu::{FailureKind, GpuContext};

#[test]
fn gpu_context_opens_and_describes_itself_and_honours_an_adapter_name() {
    let Some(ctx) = common::gpu() else { return };
    let d = ctx.describe();
    assert!(!d.is_empty());
    // The device type is in the description (the device check reads `Cpu` off it).
    assert!(d.contains(&format!("{:?}", ctx.info.device_type)), "{d}");
    assert!(ctx.limits.max_storage_buffer_binding_size >= 16 << 20);
    ctx.wait().unwrap();

    // WGPU_ADAPTER_NAME picks an adapter by name (one test, so nothing else opens a device
    // while the variable is set): the shared one's own name finds it again, a name no
    // adapter has is a clear Unavailable error listing what there is.
    let name = ctx.info.name.clone();
    std::env::set_var("WGPU_ADAPTER_NAME", name.to_uppercase());
    let again = GpuContext::new();
    std::env::set_var("WGPU_ADAPTER_NAME", "no-such-adapter-rsnet");
    let none = GpuContext::new();
    std::env::remove_var("WGPU_ADAPTER_NAME");
    assert_eq!(again.unwrap().info.name, name);
    let err = none.err().expect("no adapter has that name");
    assert_eq!(err.gpu_kind(), Some(FailureKind::Unavailable), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("no-such-adapter-rsnet") && msg.contains(&name),
        "{msg}"
    );
}
