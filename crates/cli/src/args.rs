//! Command-line values: every enum is parsed by its serde (kebab-case) name, the same name that
//! configuration files and `inspect` output use.

use serde::de::DeserializeOwned;

/// Parses `s` as the serde name of a `T` variant; the error lists the accepted names.
pub fn kebab<T: DeserializeOwned>(s: &str) -> Result<T, String> {
    serde_json::from_value(serde_json::Value::String(s.to_string())).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sp_diffusion::UnetPreset;

    #[test]
    fn parses_serde_names_and_lists_the_choices() {
        assert_eq!(kebab::<UnetPreset>("cpu-small"), Ok(UnetPreset::CpuSmall));
        let err = kebab::<UnetPreset>("huge").unwrap_err();
        assert!(err.contains("cpu-small") && err.contains("paper"), "{err}");
    }
}
