//! `reg train --device`: `cpu` trains; a CUDA device on a build without the `cuda` feature,
//! or a malformed name, is refused before any work with a message naming the flag.

use std::process::Command;

fn train(device: &str, out: &std::path::Path) -> std::process::Output {
    crate::train_support::output(
        Command::new(env!("CARGO_BIN_EXE_reg"))
            .args(["train", "--dataset", "tests/fixtures/hopper_medium-v2.hdf5"])
            .args([
                "--algo",
                "bc",
                "--steps",
                "3",
                "--batch",
                "8",
                "--eval-episodes",
                "0",
            ])
            .args(["--quiet", "--device", device, "--out"])
            .arg(out),
    )
}

#[test]
fn device_flag_selects_the_cpu_and_refuses_what_the_build_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let ok = train("cpu", &dir.path().join("cpu"));
    assert!(
        ok.status.success(),
        "--device cpu failed: {}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(dir.path().join("cpu/config.json").is_file());
    // The banner names each algorithm's own settings only: BC has no alpha or lambda.
    let banner = String::from_utf8_lossy(&ok.stderr);
    assert!(
        banner.contains("reg train: bc on") && !banner.contains("alpha"),
        "{banner}"
    );

    let bad = [
        ("tpu", "expected cpu, cuda or cuda:N"),
        ("cuda:x", "expected cpu, cuda or cuda:N"),
    ];
    for (device, message) in bad {
        let out = train(device, &dir.path().join(device.replace(':', "_")));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--device {device} was accepted");
        assert!(
            err.contains("--device") && err.contains(message),
            "{device}: {err}"
        );
    }
    if !cfg!(feature = "cuda") {
        let out = train("cuda:0", &dir.path().join("cuda"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains("--features cuda"), "{err}");
        assert!(
            !dir.path().join("cuda").exists(),
            "a refused run left a directory"
        );
    }
}
