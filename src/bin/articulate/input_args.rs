//! Options of every command that reads recordings (`#[command(flatten)]` them).

use std::path::PathBuf;

use articulate::config::InputConfig;
use articulate::formats::{Features, ReadOptions};

use clap::Args;

/// How input files (CSV, BVH, ASF/AMC) become frames; unset options come from the config's
/// `[input]` section.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct InputArgs {
    /// The ASF skeleton of AMC input (default: <stem>.asf, <subject>.asf for CMU's
    /// <subject>_<trial>.amc, or the only .asf beside the AMC file).
    #[arg(long, value_name = "FILE")]
    pub asf: Option<PathBuf>,
    /// Keep only these joints (all their channels) or channels (e.g. lowerback.rx),
    /// comma-separated; for CSV the header's names.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub joints: Option<Vec<String>>,
    /// Rotation features of BVH/AMC joints [config: input.features, default expmap].
    #[arg(long, value_enum)]
    pub features: Option<Features>,
    /// Frame rate in Hz, overriding the file's (BVH Frame Time; AMC 120 Hz), in [0.001, 100000].
    #[arg(long, value_name = "HZ", value_parser = crate::bounds::rate_hz)]
    pub rate: Option<f64>,
    /// Keep the root's translation channels (true/false; alone: true) [config:
    /// input.root_translation, default true].
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    pub root_translation: Option<bool>,
}

impl InputArgs {
    /// The read options: these arguments where given, else the config's `[input]` section.
    pub fn read_options(&self, config: &InputConfig) -> ReadOptions {
        let mut options = config.read_options();
        options.asf.clone_from(&self.asf);
        if let Some(joints) = &self.joints {
            options.joints = joints
                .iter()
                .map(|j| j.trim().to_string())
                .filter(|j| !j.is_empty())
                .collect();
        }
        if let Some(f) = self.features {
            options.features = f;
        }
        if let Some(r) = self.root_translation {
            options.root_translation = r;
        }
        options.rate_hz = self.rate;
        options
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        input: InputArgs,
    }

    fn parse(args: &[&str]) -> ReadOptions {
        let cli = Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied())).unwrap();
        let config = InputConfig {
            joints: vec!["root".into()],
            features: Features::Quat,
            root_translation: false,
        };
        cli.input.read_options(&config)
    }

    #[test]
    fn arguments_override_the_config_section() {
        let o = parse(&[]);
        assert_eq!(o.joints, ["root"]);
        assert_eq!(o.features, Features::Quat);
        assert!(!o.root_translation);
        assert_eq!((o.asf, o.rate_hz), (None, None));
        let o = parse(&[
            "--joints",
            "a, b.rx",
            "--features",
            "euler",
            "--root-translation",
            "--rate",
            "30",
            "--asf",
            "s.asf",
        ]);
        assert_eq!(o.joints, ["a", "b.rx"]);
        assert_eq!(o.features, Features::Euler);
        assert!(o.root_translation);
        assert_eq!(o.rate_hz, Some(30.0));
        assert_eq!(o.asf.as_deref(), Some(std::path::Path::new("s.asf")));
        assert!(!parse(&["--root-translation", "false"]).root_translation);
    }
}
