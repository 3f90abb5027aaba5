// Included by each node crate's `tests/cli.rs` (cargo builds a package's binary only for its
// own integration tests, so every node keeps one): the node binary as a user meets it when
// starting nodes by hand.

/// `node_cli_tests!(binary path, binary name, a topic its help must name)`.
macro_rules! node_cli_tests {
    ($exe:expr, $name:literal, $topic:literal) => {
        fn node(args: &[&str]) -> std::process::Output {
            std::process::Command::new($exe)
                .args(args)
                .output()
                .expect(concat!("start ", $name))
        }

        #[test]
        fn help_names_its_topics_and_options() {
            let out = node(&["--help"]);
            assert!(out.status.success());
            let text = String::from_utf8_lossy(&out.stdout);
            for needle in [$topic, "--run-id", "--scenario", "--set", "--wait"] {
                assert!(text.contains(needle), "{needle}: {text}");
            }
        }

        #[test]
        fn bad_input_exits_2_before_touching_shared_memory() {
            let out = node(&["--run-id", "bad id!"]);
            assert_eq!(out.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&out.stderr).contains("run id"));
            let out = node(&["--run-id", "cli_test", "--set", "vehicle.mass_kg=-1"]);
            assert_eq!(out.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&out.stderr).contains("vehicle.mass_kg = -1"));
            let out = node(&["--scenario"]);
            assert_eq!(out.status.code(), Some(2));
        }
    };
}
