//! Where a result came from: models, benchmark reports and evaluation reports record the commit
//! of the working tree they were made in, and models the digest of the data they learned from.

/// The short commit hash of the working tree, or "unknown" outside a git checkout.
pub fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into())
}

/// The SHA-256 of a file's bytes, hex.
pub fn sha256_file(path: &std::path::Path) -> std::io::Result<String> {
    use sha2::Digest;
    let data = std::fs::read(path)?;
    Ok(format!("{:x}", sha2::Sha256::digest(&data)))
}
