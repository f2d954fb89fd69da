//! Generates the recording's protobuf types from `proto/quartet.proto` and the
//! FileDescriptorSet every recording carries as its per-cycle channels' schema.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/quartet.proto");
    let set = protox::compile(["proto/quartet.proto"], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("quartet_descriptor.bin"),
        prost::Message::encode_to_vec(&set),
    )?;
    prost_build::Config::new().compile_fds(set)?;
    Ok(())
}
