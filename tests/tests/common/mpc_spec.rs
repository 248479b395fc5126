//! The parsed spec of a generated MPC instance, for tests that check the generated code against
//! what its spec says (`mpc_assembly`, `mpc_kkt`).

use cassie_codegen::spec::{MpcSpec, Source, parse_mpc_spec};
use cassie_generated::mpc::Mpc;
use std::path::Path;

/// The spec file `mpc` was generated from, parsed.
pub fn spec_of(mpc: &Mpc) -> MpcSpec {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join(mpc.spec_path)).expect("spec file");
    parse_mpc_spec(&Source {
        name: mpc.spec_path.to_string(),
        text,
    })
    .expect("spec parses")
}
