//! The AMX bf16 micro-kernel: a 32×32 f32 block of C in four tile registers, k in steps
//! of 32 (one `tdpbf16ps` is a 16×16×32 multiply-accumulate).
//!
//! Stable Rust has no AMX intrinsics, so the tile instructions are written with `asm!`;
//! the compiler never allocates tile registers, so tile state survives between the blocks.
//! Tiles: tmm0..3 the C quadrants, tmm4/5 the A tiles (16 rows × 32 bf16 of each row
//! half), tmm6/7 the B tiles (16 k-pairs × 16 columns × 2 bf16: the VNNI layout
//! [`super::gemm_bf16::PackedBf16`] stores).
//!
//! Linux enables the 8 KiB tile data state per process only on request
//! (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`); [`amx_usable`] asks once and
//! reports whether the CPU has AMX (CPUID) and the kernel granted it.

/// CPUID leaf 7 EDX: amx-bf16 (bit 22) and amx-tile (bit 24), and the kernel's permission
/// for the tile state (asked for once per process).
pub fn amx_usable() -> bool {
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    {
        use std::sync::OnceLock;
        static OK: OnceLock<bool> = OnceLock::new();
        *OK.get_or_init(|| {
            // Leaf 7 is read only where leaf 0 says it exists.
            // (`unsafe` for the toolchains before CPUID became a safe intrinsic.)
            #[allow(unused_unsafe)]
            let max = unsafe { std::arch::x86_64::__cpuid(0) }.eax;
            if max < 7 {
                return false;
            }
            #[allow(unused_unsafe)]
            let edx = unsafe { std::arch::x86_64::__cpuid_count(7, 0) }.edx;
            let cpu = edx & (1 << 22) != 0 && edx & (1 << 24) != 0;
            cpu && request_tile_state()
        })
    }
    #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
    false
}

/// `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`: the permission is process-wide
/// and inherited by threads created later.
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request_tile_state() -> bool {
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: a plain Linux syscall; it touches no memory of ours.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

/// The tile configuration: palette 1, all eight tiles 16 rows × 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const fn config() -> TileConfig {
    let mut c = [0u8; 64];
    c[0] = 1; // palette
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64; // bytes per row (colsb, little-endian u16)
        c[48 + t] = 16; // rows
        t += 1;
    }
    TileConfig(c)
}
static CONFIG: TileConfig = config();

/// Loads the tile configuration on this thread (before [`block`]).
///
/// # Safety
/// Only where [`amx_usable`] is true.
#[cfg(target_arch = "x86_64")]
pub unsafe fn begin() {
    std::arch::asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly));
}

/// Releases this thread's tile state (so context switches need not save it).
///
/// # Safety
/// Only where [`amx_usable`] is true.
#[cfg(target_arch = "x86_64")]
pub unsafe fn end() {
    std::arch::asm!("tilerelease", options(nostack, nomem));
}

/// `C[32×32] = Σ_s A_s · B_s` over the k-steps `s` of `koffs`: step s reads 32 bf16 of each
/// of A's 32 rows at `a + r·lda + koffs[s]` (rows packed contiguously, or a shifted window
/// of a bf16 activation buffer read in place), and k-pair rows `16·s..16·s+16` of the two
/// packed 16-column panels `b0`/`b1` (64 bytes each); `c` is 32 rows of 32 f32.
///
/// # Safety
/// After [`begin`] on this thread; the pointers valid for those extents.
#[cfg(target_arch = "x86_64")]
pub unsafe fn block(
    a: *const u16,
    lda: usize,
    koffs: &[usize],
    b0: *const u16,
    b1: *const u16,
    c: *mut f32,
) {
    use std::arch::asm;
    let sa = lda * 2; // A row stride in bytes
    let a1 = a.add(16 * lda);
    asm!(
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3",
        options(nostack, nomem)
    );
    let sb = 64usize;
    for (kb, &off) in koffs.iter().enumerate() {
        asm!(
            "tileloadd tmm4, [{a0} + {sa}*1]",
            "tileloadd tmm5, [{a1} + {sa}*1]",
            "tileloadd tmm6, [{b0} + {sb}*1]",
            "tileloadd tmm7, [{b1} + {sb}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            a0 = in(reg) a.add(off),
            a1 = in(reg) a1.add(off),
            b0 = in(reg) b0.add(kb * 16 * 32),
            b1 = in(reg) b1.add(kb * 16 * 32),
            sa = in(reg) sa,
            sb = in(reg) sb,
            options(nostack, readonly)
        );
    }
    let sc = 32 * 4usize;
    asm!(
        "tilestored [{c0} + {sc}*1], tmm0",
        "tilestored [{c1} + {sc}*1], tmm1",
        "tilestored [{c2} + {sc}*1], tmm2",
        "tilestored [{c3} + {sc}*1], tmm3",
        c0 = in(reg) c,
        c1 = in(reg) c.add(16),
        c2 = in(reg) c.add(16 * 32),
        c3 = in(reg) c.add(16 * 32 + 16),
        sc = in(reg) sc,
        options(nostack)
    );
}

/// Stand-ins where there is no x86-64: never called ([`amx_usable`] is false).
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn begin() {}
/// Stand-in (see [`begin`]).
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn end() {}
/// Stand-in (see [`begin`]).
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn block(
    _: *const u16,
    _: usize,
    _: &[usize],
    _: *const u16,
    _: *const u16,
    _: *mut f32,
) {
    unreachable!("no AMX off x86-64")
}
