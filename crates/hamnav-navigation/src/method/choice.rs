//! Which safety method a run flies ([`MethodChoice`], `--method` and `[method]`), named the
//! same in every output and parsed from that name.

/// The safety method of a run (`--method`), named the same in every output and parsed from
/// that name ([`str::parse`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MethodChoice {
    /// The paper's reference governor on the dynamic safety margin (Theorem 1).
    #[default]
    Governor,
    /// The controller tracking a carrot along the path at a fixed speed: no safety layer.
    Direct,
    /// The carrot with the wrench filtered by a high-order CBF QP.
    CbfQp,
}

impl MethodChoice {
    /// Every method, in the order of the outputs.
    pub const ALL: [Self; 3] = [Self::Governor, Self::Direct, Self::CbfQp];

    /// The name in every output.
    pub fn name(self) -> &'static str {
        match self {
            Self::Governor => "governor",
            Self::Direct => "direct",
            Self::CbfQp => "cbf-qp",
        }
    }

    /// What the method does, in a sentence (for help texts).
    pub fn help(self) -> &'static str {
        match self {
            Self::Governor => "the paper's reference governor on the dynamic safety margin (Theorem 1)",
            Self::Direct => {
                "the controller tracking a carrot along the path at a fixed speed: no safety layer"
            }
            Self::CbfQp => "the carrot with the wrench filtered by a high-order CBF QP",
        }
    }
}

/// A method name that is none of [`MethodChoice::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method {name:?}: expected one of governor, direct, cbf-qp")]
pub struct UnknownMethod {
    /// The name given.
    pub name: String,
}

impl std::str::FromStr for MethodChoice {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| UnknownMethod { name: s.to_string() })
    }
}

impl std::fmt::Display for MethodChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
