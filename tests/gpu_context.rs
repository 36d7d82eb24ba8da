mod common;

#[test]
fn gpu_context_opens_and_describes_itself() {
    let Some(ctx) = common::gpu() else { return };
    let d = ctx.describe();
    assert!(!d.is_empty());
    assert!(ctx.limits.max_storage_buffer_binding_size >= 16 << 20);
    ctx.wait().unwrap();
}
