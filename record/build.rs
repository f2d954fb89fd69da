//! Generates the recording's protobuf types from `proto/quartet.proto` and the
//! FileDescriptorSet every recording carries as its per-cycle channels' schema.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/quartet.proto");
    let set = protox::compile(["proto/quartet.proto"], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    // The recordings' copy without the comments (6.8 → ~1.5 KB, once per schema in every
    // file); the generated Rust keeps them as its doc comments.
    let mut bare = set.clone();
    for f in &mut bare.file {
        f.source_code_info = None;
    }
    std::fs::write(
        out.join("quartet_descriptor.bin"),
        prost::Message::encode_to_vec(&bare),
    )?;
    prost_build::Config::new().compile_fds(set)?;
    Ok(())
}
