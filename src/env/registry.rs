//! The domain registry: a domain named by its `env` string plus its parameter table.
//!
//! [`DomainSpec`] is what an experiment file's `[domain]` table holds
//! (`env = "puddle-world"` and the domain's parameters) and what
//! `emrl rollout --env … --set KEY=VALUE` builds. Parsing goes through
//! [`DomainSpec::from_table`], which rejects an unknown env or key with a
//! "did you mean", names the key whose value has the wrong type, and validates
//! the parameters once; [`DomainSpec::build`] makes the environment.
//!
//! Each domain answers for itself through its parameter type's [`DomainParams`]
//! (dimensions, actions, arrows, reward range, episode length, true values) and
//! the [`LoadedDomain`] it loads (environments, map raster, picture): the
//! registry only dispatches, and the layers above ask it instead of naming domains.
//!
//! Adding a domain: its module in `src/env/` and one line in the `registry!`
//! invocation below (variant, parameter type, env name). The parameter type
//! derives `Serialize` + `Deserialize` (`deny_unknown_fields`), has
//! `fn check(&self) -> Result<_, ParamError>` and implements [`DomainParams`];
//! the compiler asks for each.

use super::domain::{DomainInfo, DomainParams, LoadedDomain, TrueValues};
use super::robot_nav::{RobotNavError, RobotNavParams};
use super::{
    AcrobotParams, BoyanChainParams, CartPoleParams, Environment, MountainCarParams,
    PuddleWorldParams,
};
use crate::params::{did_you_mean, ParamError};
use serde::de::{self, DeserializeOwned, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::Path;
use std::sync::Arc;
use thiserror::Error;

/// Errors of the registry: a bad `env`, key or value (one line each: names
/// from the input are shown escaped).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DomainError {
    #[error("unknown env '{}'{}; the envs are: {}", found.escape_debug(), hint(suggestion), ENV_NAMES.join(", "))]
    UnknownEnv {
        found: String,
        suggestion: Option<String>,
    },
    #[error("the domain table has no 'env' key (a string, one of: {})", ENV_NAMES.join(", "))]
    MissingEnv,
    #[error("{env}: unknown key '{}'{}; the keys are: {}", key.escape_debug(), hint(suggestion), allowed.join(", "))]
    UnknownKey {
        env: String,
        key: String,
        suggestion: Option<String>,
        allowed: Vec<String>,
    },
    #[error("{env}.{key}: {message}")]
    BadValue {
        env: String,
        key: String,
        message: String,
    },
    #[error("{env}: {message}")]
    BadTable { env: String, message: String },
    #[error("{env}: {error}")]
    Invalid { env: String, error: ParamError },
    /// A robot-nav map that cannot be loaded (the message names the file and field).
    #[error("{env}: {message}")]
    Map { env: String, message: String },
}

/// The error of a domain's checks ([`DomainParams::Error`]), as a [`DomainError`].
pub trait IntoDomainError {
    fn into_domain_error(self, env: &str) -> DomainError;
}

impl IntoDomainError for ParamError {
    fn into_domain_error(self, env: &str) -> DomainError {
        DomainError::Invalid {
            env: env.into(),
            error: self,
        }
    }
}

impl IntoDomainError for RobotNavError {
    fn into_domain_error(self, env: &str) -> DomainError {
        match self {
            RobotNavError::Param(error) => DomainError::Invalid {
                env: env.into(),
                error,
            },
            RobotNavError::Map(e) => DomainError::Map {
                env: env.into(),
                message: e.to_string(),
            },
        }
    }
}

fn hint(suggestion: &Option<String>) -> String {
    suggestion
        .as_ref()
        .map(|s| format!(" (did you mean '{s}'?)"))
        .unwrap_or_default()
}

/// Declares the domains once: the enum, the list of names and the per-domain
/// parameter parsing all come from this table.
macro_rules! registry {
    ($( $(#[$doc:meta])* $variant:ident($params:ty) = $name:literal ),+ $(,)?) => {
        /// A domain and its parameters (internally tagged by `env`, e.g.
        /// `{ env = "mountain-car", variant = "gymnasium" }`).
        ///
        /// Deserializing goes through [`DomainSpec::from_domain_table`], so an
        /// experiment file gets the same checks and messages as `rollout --set`.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(tag = "env", rename_all = "kebab-case")]
        pub enum DomainSpec {
            $( $(#[$doc])* $variant($params), )+
        }

        /// The env names, as experiment files and `--env` spell them.
        pub const ENV_NAMES: &[&str] = &[$($name),+];

        impl DomainSpec {
            /// The env name (`puddle-world`, …).
            pub fn env_name(&self) -> &'static str {
                match self {
                    $( DomainSpec::$variant(_) => $name, )+
                }
            }

            /// Parses the parameter table (without the `env` key) of the named domain.
            pub fn from_table(env: &str, table: &toml::Table) -> Result<DomainSpec, DomainError> {
                let spec = DomainSpec::parse(env, table)?;
                match &spec {
                    $( DomainSpec::$variant(p) => {
                        p.check().map_err(|e| e.into_domain_error($name))?;
                    } )+
                }
                Ok(spec)
            }

            /// Parses the parameter table of the named domain without checking the
            /// values (or reading files).
            fn parse(env: &str, table: &toml::Table) -> Result<DomainSpec, DomainError> {
                match env {
                    $( $name => Ok(DomainSpec::$variant(parse_params($name, table)?)), )+
                    _ => Err(DomainError::UnknownEnv {
                        found: env.into(),
                        suggestion: did_you_mean(env, ENV_NAMES).map(str::to_owned),
                    }),
                }
            }

            /// The parameter keys the named domain accepts.
            pub fn keys(env: &str) -> Option<&'static [&'static str]> {
                match env {
                    $( $name => Some(field_names::<$params>()), )+
                    _ => None,
                }
            }

            /// The domain's facts ([`DomainParams::info`]).
            pub fn info(&self) -> DomainInfo {
                match self {
                    $( DomainSpec::$variant(p) => p.info(), )+
                }
            }

            /// The facts of a `[domain]` table read without checking its values or
            /// reading its files (`None` if it does not parse), e.g. for the cost
            /// estimate of a run split into shards.
            pub fn info_of_table(table: &toml::Table) -> Option<DomainInfo> {
                let (env, rest) = split_env(table).ok()?;
                DomainSpec::parse(&env, &rest).ok().map(|d| d.info())
            }

            /// The paths of the files the domain reads, made absolute
            /// ([`DomainParams::make_paths_absolute`]).
            pub fn make_paths_absolute(&mut self) {
                match self {
                    $( DomainSpec::$variant(p) => p.make_paths_absolute(), )+
                }
            }

            /// The true values of the uniformly random policy, where the domain knows them.
            pub fn uniform_random_values(&self) -> Option<TrueValues> {
                match self {
                    $( DomainSpec::$variant(p) => p.uniform_random_values(), )+
                }
            }

            /// Checks the domain and reads its files once ([`DomainParams::load`]); a
            /// relative path is relative to `base` (or the working directory).
            pub fn load(&self, base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, DomainError> {
                match self {
                    $( DomainSpec::$variant(p) => p.load(base).map_err(|e| e.into_domain_error($name)), )+
                }
            }
        }
    };
}

registry! {
    /// Boyan's chain ([`super::BoyanChain`]).
    BoyanChain(BoyanChainParams) = "boyan-chain",
    /// Puddle World ([`super::PuddleWorld`]).
    PuddleWorld(PuddleWorldParams) = "puddle-world",
    /// Mountain Car ([`super::MountainCar`]).
    MountainCar(MountainCarParams) = "mountain-car",
    /// Robot navigation on an occupancy-grid map ([`super::robot_nav::RobotNav`]).
    RobotNav(RobotNavParams) = "robot-nav",
    /// Acrobot, as Gymnasium's Acrobot-v1 ([`super::Acrobot`]).
    Acrobot(AcrobotParams) = "acrobot",
    /// Cart-pole, as Gymnasium's CartPole-v1 ([`super::CartPole`]).
    CartPole(CartPoleParams) = "cart-pole",
}

impl DomainSpec {
    /// Parses a whole `[domain]` table: its `env` key names the domain, the
    /// other keys are the domain's parameters.
    pub fn from_domain_table(table: &toml::Table) -> Result<DomainSpec, DomainError> {
        let (env, rest) = split_env(table)?;
        DomainSpec::from_table(&env, &rest)
    }

    /// Parses a whole `[domain]` table and loads it, its relative paths relative to
    /// `base` (an experiment file's folder): the spec as written and the loaded
    /// domain.
    pub fn load_domain_table(
        table: &toml::Table,
        base: Option<&Path>,
    ) -> Result<(DomainSpec, Arc<dyn LoadedDomain>), DomainError> {
        let (env, rest) = split_env(table)?;
        let spec = DomainSpec::parse(&env, &rest)?;
        let loaded = spec.load(base)?;
        Ok((spec, loaded))
    }

    /// Builds the environment (its random stream starts at seed 0; reset with a
    /// seed to choose one).
    pub fn build(&self) -> Result<Box<dyn Environment>, DomainError> {
        Ok(self.load(None)?.build(0))
    }

    /// An RGB picture of `state`, `w × h × 3` bytes, row-major from the top; the
    /// error says when the domain has none (or its files no longer load).
    pub fn frame(&self, state: &[f64], w: usize, h: usize) -> Result<Vec<u8>, String> {
        let loaded = self.load(None).map_err(|e| e.to_string())?;
        loaded.frame(state, w, h).ok_or_else(|| {
            format!(
                "{} has no picture (every domain but the chain has one)",
                self.env_name()
            )
        })
    }
}

impl<'de> Deserialize<'de> for DomainSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let table = toml::Table::deserialize(deserializer)?;
        DomainSpec::from_domain_table(&table).map_err(de::Error::custom)
    }
}

/// The `env` key of a whole `[domain]` table and the other keys.
fn split_env(table: &toml::Table) -> Result<(String, toml::Table), DomainError> {
    let env = match table.get("env") {
        Some(toml::Value::String(s)) => s.clone(),
        _ => return Err(DomainError::MissingEnv),
    };
    let mut rest = table.clone();
    rest.remove("env");
    Ok((env, rest))
}

/// Deserializes a parameter struct (every field has a default) from `table`,
/// rejecting unknown keys with a suggestion and naming the key of a bad value.
fn parse_params<T: DeserializeOwned>(env: &str, table: &toml::Table) -> Result<T, DomainError> {
    let allowed = field_names::<T>();
    for key in table.keys() {
        if !allowed.contains(&key.as_str()) {
            return Err(DomainError::UnknownKey {
                env: env.into(),
                key: key.clone(),
                suggestion: did_you_mean(key, allowed).map(str::to_owned),
                allowed: allowed.iter().map(|s| s.to_string()).collect(),
            });
        }
    }
    crate::params::from_table::<T>(table).map_err(|e| match e.key() {
        // The key at fault leads the message; serde's path names the value inside it.
        Some(key) => DomainError::BadValue {
            env: env.into(),
            key: key.to_string(),
            message: if e.path == key {
                e.message
            } else {
                format!("{} in `{}`", e.message, e.path)
            },
        },
        None => DomainError::BadTable {
            env: env.into(),
            message: e.message,
        },
    })
}

/// The field names of a struct with derived `Deserialize`, read from the
/// derive's own list (so it cannot drift from the struct). Empty for types that
/// do not deserialize as a struct.
pub fn field_names<T: DeserializeOwned>() -> &'static [&'static str] {
    struct Probe<'a>(&'a mut &'static [&'static str]);
    #[derive(Debug)]
    struct Stop;
    impl fmt::Display for Stop {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("field-name probe")
        }
    }
    impl std::error::Error for Stop {}
    impl de::Error for Stop {
        fn custom<M: fmt::Display>(_: M) -> Self {
            Stop
        }
    }
    impl<'de> Deserializer<'de> for Probe<'_> {
        type Error = Stop;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
            Err(Stop)
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _name: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Stop> {
            *self.0 = fields;
            Err(Stop)
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
            option unit unit_struct newtype_struct seq tuple tuple_struct map enum identifier ignored_any
        }
    }
    let mut fields: &'static [&'static str] = &[];
    let _ = T::deserialize(Probe(&mut fields));
    fields
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::mountain_car::Variant;
    use crate::env::{BoyanChain, MountainCar, PuddleWorld};

    fn table(src: &str) -> toml::Table {
        src.parse().unwrap()
    }

    #[test]
    fn every_name_parses_with_defaults_and_builds() {
        for &name in ENV_NAMES {
            let spec = DomainSpec::from_table(name, &toml::Table::new()).unwrap();
            assert_eq!(spec.env_name(), name);
            let mut env = spec.build().unwrap();
            assert_eq!(env.name(), name);
            let s = env.reset(Some(1));
            assert!(env.bounds().contains(&s), "{name}: {s:?}");
            assert!(!DomainSpec::keys(name).unwrap().is_empty());
        }
        assert_eq!(
            DomainSpec::keys("puddle-world").unwrap(),
            &["noise", "time_limit", "start"]
        );
    }

    /// Each domain's descriptor says what its environment does: dimensions,
    /// actions, one arrow per action, rewards inside the range over random steps,
    /// expected steps within the time limit; the table's descriptor is the spec's.
    #[test]
    fn descriptors_match_the_built_environments() {
        use rand::{Rng as _, SeedableRng as _};
        let variants = [
            ("boyan-chain", "n = 98"),
            ("puddle-world", "noise = 0"),
            ("mountain-car", "variant = 'gymnasium'"),
            ("robot-nav", "map = 's2'"),
        ];
        let tables = ENV_NAMES
            .iter()
            .map(|&name| (name, toml::Table::new()))
            .chain(variants.iter().map(|&(name, src)| (name, table(src))));
        for (name, t) in tables {
            let spec = DomainSpec::from_table(name, &t).unwrap();
            let info = spec.info();
            let mut env = spec.build().unwrap();
            assert_eq!(info.obs_dim, env.bounds().dim(), "{name}");
            assert_eq!(info.n_actions, env.num_actions(), "{name}");
            if let Some(d) = &info.action_directions {
                assert_eq!(d.len(), info.n_actions, "{name}");
                assert!(info.obs_dim >= 2, "{name}");
            }
            let [lo, hi] = info.reward_range;
            assert!(lo <= hi, "{name}");
            assert!(info.expected_steps >= 1.0, "{name}");
            assert!(
                info.expected_steps <= env.time_limit().unwrap_or(usize::MAX) as f64,
                "{name}"
            );
            let mut whole = t.clone();
            whole.insert("env".into(), name.into());
            assert_eq!(DomainSpec::info_of_table(&whole), Some(info.clone()));
            let (spec2, loaded) = DomainSpec::load_domain_table(&whole, None).unwrap();
            assert_eq!(spec2, spec);
            assert_eq!(loaded.build(0).num_actions(), info.n_actions);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            env.reset(Some(3));
            for _ in 0..2000 {
                let o = env.step(rng.gen_range(0..info.n_actions)).unwrap();
                assert!(
                    (lo..=hi).contains(&o.reward),
                    "{name}: reward {} outside {:?}",
                    o.reward,
                    info.reward_range
                );
                assert_eq!(o.observation.len(), info.obs_dim);
                if o.terminated || o.truncated {
                    env.reset(None);
                }
            }
        }
        // Only the chain knows its true values; only the robot has a map.
        for &name in ENV_NAMES {
            let spec = DomainSpec::from_table(name, &toml::Table::new()).unwrap();
            let loaded = spec.load(None).unwrap();
            assert_eq!(
                spec.uniform_random_values().is_some(),
                name == "boyan-chain"
            );
            assert_eq!(loaded.map_raster().is_some(), name == "robot-nav");
            assert_eq!(loaded.inputs().is_empty(), name != "robot-nav");
            assert_eq!(
                spec.frame(&spec.build().unwrap().reset(Some(1)), 16, 12)
                    .map(|f| f.len())
                    .ok(),
                (name != "boyan-chain").then_some(16 * 12 * 3),
                "{name}"
            );
        }
        assert_eq!(DomainSpec::info_of_table(&table("env = 'nope'")), None);
        assert_eq!(
            DomainSpec::info_of_table(&table("env = 'puddle-world'\nnosie = 1")),
            None
        );
    }

    #[test]
    fn domain_tables_parse_and_round_trip() {
        let spec =
            DomainSpec::from_domain_table(&table("env = 'mountain-car'\nvariant = 'gymnasium'"))
                .unwrap();
        assert_eq!(
            spec,
            DomainSpec::MountainCar(MountainCarParams {
                variant: Variant::Gymnasium,
                time_limit: None
            })
        );
        assert_eq!(spec.build().unwrap().time_limit(), Some(200));
        let spec = DomainSpec::from_domain_table(&table(
            "env = 'puddle-world'\nnoise = 0\nstart = [0.2, 0.5]",
        ))
        .unwrap();
        assert_eq!(
            spec,
            DomainSpec::PuddleWorld(PuddleWorldParams {
                noise: 0.0,
                time_limit: 1000,
                start: Some([0.2, 0.5])
            })
        );
        // Serialize (tagged by env) and read back through Deserialize.
        let text = toml::to_string(&spec).unwrap();
        assert!(text.contains("env = \"puddle-world\""), "{text}");
        let back: DomainSpec = toml::from_str(&text).unwrap();
        assert_eq!(back, spec);
        // Embedded in a larger struct, as experiment files do.
        #[derive(Deserialize)]
        struct File {
            domain: DomainSpec,
        }
        let f: File = toml::from_str("[domain]\nenv = 'boyan-chain'\nn = 98").unwrap();
        assert_eq!(
            f.domain,
            DomainSpec::BoyanChain(BoyanChainParams {
                n: 98,
                time_limit: 1000
            })
        );
        let err = toml::from_str::<File>("[domain]\nenv = 'boyan-chain'\nsize = 98")
            .err()
            .unwrap();
        assert!(err.to_string().contains("unknown key 'size'"), "{err}");
    }

    #[test]
    fn robot_nav_is_registered_and_map_errors_name_the_file() {
        let spec =
            DomainSpec::from_table("robot-nav", &table("map = \"s2\"\nradius = 0.3")).unwrap();
        let env = spec.build().unwrap();
        assert_eq!(env.num_actions(), 8);
        assert_eq!(env.bounds().high, vec![20.0, 15.0]);
        let e = DomainSpec::from_table("robot-nav", &table("map = \"/nonexistent/m.yaml\""))
            .unwrap_err();
        assert!(matches!(&e, DomainError::Map { .. }), "{e}");
        assert!(e.to_string().contains("/nonexistent/m.yaml"), "{e}");
        let e = DomainSpec::from_table("robot-nav", &table("radius = -1")).unwrap_err();
        assert!(
            matches!(&e, DomainError::Invalid { error, .. } if error.field == "radius"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_problem() {
        let e = DomainSpec::from_table("puddle-wrld", &toml::Table::new()).unwrap_err();
        assert_eq!(
            e,
            DomainError::UnknownEnv {
                found: "puddle-wrld".into(),
                suggestion: Some("puddle-world".into())
            }
        );
        assert!(e.to_string().contains("did you mean 'puddle-world'"));
        let e = DomainSpec::from_table("puddle-world", &table("nosie = 0.1")).unwrap_err();
        assert!(
            matches!(&e, DomainError::UnknownKey { key, suggestion: Some(s), .. } if key == "nosie" && s == "noise")
        );
        assert!(e.to_string().contains("did you mean 'noise'"), "{e}");
        let e = DomainSpec::from_table("mountain-car", &table("variant = 'gym'")).unwrap_err();
        assert!(
            matches!(&e, DomainError::BadValue { key, .. } if key == "variant"),
            "{e}"
        );
        assert!(
            e.to_string().contains("rl-glue") && e.to_string().contains("gymnasium"),
            "{e}"
        );
        let e =
            DomainSpec::from_table("boyan-chain", &table("n = -1\ntime_limit = 5")).unwrap_err();
        assert!(
            matches!(&e, DomainError::BadValue { key, .. } if key == "n"),
            "{e}"
        );
        let e = DomainSpec::from_table("boyan-chain", &table("n = 2")).unwrap_err();
        assert!(
            matches!(&e, DomainError::Invalid { error, .. } if error.field == "n"),
            "{e}"
        );
        let e = DomainSpec::from_table("puddle-world", &table("noise = -0.5")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "puddle-world: noise: found -0.5, allowed a finite number >= 0"
        );
        assert_eq!(
            DomainSpec::from_domain_table(&table("noise = 1")),
            Err(DomainError::MissingEnv)
        );
    }

    #[test]
    fn built_domains_are_send() {
        fn send<T: Send>(_: &T) {}
        fn clone_send<T: Send + Clone>() {}
        clone_send::<BoyanChain>();
        clone_send::<PuddleWorld>();
        clone_send::<MountainCar>();
        clone_send::<DomainSpec>();
        send(
            &DomainSpec::from_table("boyan-chain", &toml::Table::new())
                .unwrap()
                .build()
                .unwrap(),
        );
    }
}
