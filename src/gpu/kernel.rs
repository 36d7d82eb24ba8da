//! What the GPU runtime knows of a kernel: nothing but what its owner declares. Each
//! consumer (the network in [`super::net_kernels`], the planner, the robot loop) defines its
//! kernels as `static` [`KernelDef`]s beside its host code and shaders, and names a compiled
//! variant with a [`KernelKey`]; the runtime's [`super::pipelines::Pipelines`] compiles and
//! caches whatever key it is given.

use super::tiling::TileSet;

/// A kernel's constants substituted into its WGSL (tile widths, group counts): two numbers,
/// meaning what the kernel's owner says; `[0, 0]` for a kernel without variants.
pub type Variant = [u32; 2];

/// One compute kernel, as its owner declares it. Declare it as a `static`: a [`KernelKey`]
/// tells kernels apart by the definition's address.
#[derive(Debug)]
pub struct KernelDef {
    /// Entry point, also the pipeline's label.
    pub entry: &'static str,
    /// The complete WGSL module for a variant, built for a tile set: the key's own, or the
    /// device's for a key that carries none.
    pub source: fn(Variant, TileSet) -> String,
    /// Whether the module may compile without wgpu's runtime checks (bounds clamps, loop
    /// counters, division guards) and without zeroing workgroup memory: true only where the
    /// owner states, beside the definition, why every index it forms is in bounds of the
    /// extents the host checks before binding (`kernels::OpSpec::extents`), every loop
    /// ends, every divisor is non-zero and every workgroup array element is written before
    /// it is read.
    pub trusted: bool,
}

/// One compiled pipeline: a kernel, its variant, and the tile set it is built for (`None`:
/// the device's).
#[derive(Clone, Copy)]
pub struct KernelKey {
    def: &'static KernelDef,
    variant: Variant,
    tiles: Option<TileSet>,
}

impl KernelKey {
    /// `def` without variants, built for the device's tile set.
    pub const fn of(def: &'static KernelDef) -> KernelKey {
        KernelKey {
            def,
            variant: [0, 0],
            tiles: None,
        }
    }

    /// `def` with `variant`, built for `tiles` (`None`: the device's).
    pub const fn new(def: &'static KernelDef, variant: Variant, tiles: Option<TileSet>) -> Self {
        KernelKey {
            def,
            variant,
            tiles,
        }
    }

    /// Whether this is a variant of `def`.
    pub fn is(&self, def: &'static KernelDef) -> bool {
        std::ptr::eq(self.def, def)
    }

    /// The substituted constants.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// The tile set the key carries (`None`: the device's).
    pub fn tiles(&self) -> Option<TileSet> {
        self.tiles
    }

    /// The entry point.
    pub fn entry(&self) -> &'static str {
        self.def.entry
    }

    /// Whether its modules may compile without runtime checks ([`KernelDef::trusted`]).
    pub fn trusted(&self) -> bool {
        self.def.trusted
    }

    /// The WGSL module on a device whose kernels take the tile set `device`.
    pub fn source_on(&self, device: TileSet) -> String {
        (self.def.source)(self.variant, self.tiles.unwrap_or(device))
    }

    /// The WGSL module with the standard tile set (the validation tests' view).
    pub fn source(&self) -> String {
        self.source_on(TileSet::Standard)
    }
}

impl PartialEq for KernelKey {
    fn eq(&self, o: &Self) -> bool {
        std::ptr::eq(self.def, o.def) && self.variant == o.variant && self.tiles == o.tiles
    }
}

impl Eq for KernelKey {}

impl std::hash::Hash for KernelKey {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        std::ptr::hash(self.def, h);
        self.variant.hash(h);
        self.tiles.hash(h);
    }
}

impl std::fmt::Debug for KernelKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.def.entry)?;
        if self.variant != [0, 0] {
            write!(f, "{:?}", self.variant)?;
        }
        if let Some(t) = self.tiles {
            write!(f, " {t:?}")?;
        }
        Ok(())
    }
}

/// The workgroup-size line of kernels built for a tile set (`@workgroup_size(WG)` and
/// their workgroup arrays follow it).
pub const WG_DECL: &str = "const WG: u32 = ";

/// `src` with its line starting `decl` replaced by `decl` `value` `u;`.
pub fn substitute(src: &str, decl: &str, value: u32) -> String {
    let line = src
        .lines()
        .find(|l| l.starts_with(decl))
        .unwrap_or_else(|| panic!("shader has no `{decl}` line"));
    src.replacen(line, &format!("{decl}{value}u;"), 1)
}

/// Checks every kernel owner's tests share: modules parse and validate, declared layouts
/// match their host mirrors, workgroup shapes fit the tile set.
#[cfg(test)]
pub(crate) mod testing {
    use super::{KernelKey, TileSet};
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    use std::collections::HashMap;

    /// `src` parsed and validated (panics naming `name`).
    pub(crate) fn validate(name: &str, src: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        Validator::new(ValidationFlags::all(), Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        module
    }

    /// Every key's module validates and has its entry point.
    pub(crate) fn validate_all(keys: &[KernelKey]) {
        for key in keys {
            let m = validate(&format!("{key:?}"), &key.source());
            assert!(
                m.entry_points.iter().any(|e| e.name == key.entry()),
                "{key:?}: no entry point {}",
                key.entry()
            );
        }
    }

    /// `(workgroup bytes, invocations)` of `key`'s module on a `device` tile set.
    pub(crate) fn workgroup_shape(key: KernelKey, device: TileSet) -> (u32, u32) {
        let m = validate(&format!("{key:?}"), &key.source_on(device));
        let bytes = m
            .global_variables
            .iter()
            .filter(|(_, v)| v.space == naga::AddressSpace::WorkGroup)
            .map(|(_, v)| m.types[v.ty].inner.size(m.to_ctx()))
            .sum();
        let ep = m
            .entry_points
            .iter()
            .find(|e| e.name == key.entry())
            .unwrap();
        (bytes, ep.workgroup_size.iter().product())
    }

    /// Storage buffers `key`'s module binds.
    pub(crate) fn storage_buffers(key: KernelKey) -> u32 {
        let m = validate(&format!("{key:?}"), &key.source());
        m.global_variables
            .iter()
            .filter(|(_, v)| matches!(v.space, naga::AddressSpace::Storage { .. }))
            .count() as u32
    }

    /// A host struct's layout: `(WGSL name, [(member, offset, size)], size)`.
    pub(crate) type HostLayout = (&'static str, Vec<(&'static str, usize, usize)>, usize);

    /// Every struct the modules of `keys` bind as uniform or storage (directly or as an
    /// array's element) has a mirror in `host` with the same member names, offsets and
    /// sizes, and the same size; every mirror is bound by some module.
    pub(crate) fn layouts_match(keys: &[KernelKey], host: Vec<HostLayout>) {
        let mut by_name: HashMap<&str, (Vec<(&str, usize, usize)>, usize)> = HashMap::new();
        for (name, fields, size) in host {
            assert!(
                by_name.insert(name, (fields, size)).is_none(),
                "{name} twice"
            );
        }
        let mut seen = std::collections::HashSet::new();
        for key in keys {
            let src = key.source();
            let m = validate(&format!("{key:?}"), &src);
            for (_, var) in m.global_variables.iter() {
                if !matches!(
                    var.space,
                    naga::AddressSpace::Uniform | naga::AddressSpace::Storage { .. }
                ) {
                    continue;
                }
                let mut ty = &m.types[var.ty];
                if let naga::TypeInner::Array { base, .. } = ty.inner {
                    ty = &m.types[base];
                }
                let naga::TypeInner::Struct { members, span } = &ty.inner else {
                    continue;
                };
                let name = ty.name.as_deref().unwrap_or("?");
                let (fields, size) = by_name
                    .get(name)
                    .unwrap_or_else(|| panic!("{key:?}: WGSL struct {name} has no host mirror"));
                let wgsl: Vec<(String, usize, usize)> = members
                    .iter()
                    .map(|mb| {
                        let sz = m.types[mb.ty].inner.size(m.to_ctx()) as usize;
                        (mb.name.clone().unwrap_or_default(), mb.offset as usize, sz)
                    })
                    .collect();
                let rust: Vec<(String, usize, usize)> = fields
                    .iter()
                    .map(|&(n, o, s)| (n.to_string(), o, s))
                    .collect();
                assert_eq!(wgsl, rust, "{key:?}: {name} members (name, offset, size)");
                assert_eq!(*span as usize, *size, "{key:?}: {name} size");
                seen.insert(name.to_string());
            }
        }
        for name in by_name.keys() {
            assert!(
                seen.contains(*name),
                "host struct {name} is bound by no shader"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn src(_: Variant, t: TileSet) -> String {
        format!("// {}", t.invocations())
    }
    static A: KernelDef = KernelDef {
        entry: "a",
        source: src,
        trusted: false,
    };
    static B: KernelDef = KernelDef {
        entry: "a",
        source: src,
        trusted: false,
    };

    #[test]
    fn keys_tell_kernels_apart_by_definition_variant_and_tiles() {
        use std::collections::HashSet;
        let keys = [
            KernelKey::of(&A),
            KernelKey::of(&B),
            KernelKey::new(&A, [1, 0], None),
            KernelKey::new(&A, [0, 0], Some(TileSet::Small)),
        ];
        let set: HashSet<KernelKey> = keys.iter().copied().collect();
        assert_eq!(set.len(), 4, "same entry name, still two kernels");
        assert!(keys[0].is(&A) && !keys[1].is(&A));
        assert_eq!(KernelKey::of(&A), KernelKey::new(&A, [0, 0], None));
        // a key without its own tile set is built for the device's
        assert_eq!(keys[0].source_on(TileSet::Small), "// 128");
        assert_eq!(keys[3].source_on(TileSet::Standard), "// 128");
    }

    #[test]
    fn substitution_replaces_one_line() {
        let s = substitute("const WG: u32 = 256u;\nx", WG_DECL, 128);
        assert_eq!(s, "const WG: u32 = 128u;\nx");
    }
}
