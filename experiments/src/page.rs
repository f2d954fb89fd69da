//! The reproduction page (`docs/experiments.md`), rendered from a template whose every
//! figure is the experiments' output: no number on it is typed by hand, and a test keeps
//! the page equal to what the program gives now.
//!
//! In the template, `{{PATH|N}}` is the number at PATH of the experiments' JSON (keys joined
//! by `/`, the experiment first: `fig9/gpc/motor_load`) with N decimals; `{{A ÷ B|N}}` their
//! ratio; `{{verdict A < B}}` (or `>`) is "holds" when the comparison does, else "does not
//! hold" (B may be a number, a bound the template states). Anything else between `{{` and
//! `}}`, or a path the JSON does not have, is an error naming it.

use serde_json::Value;

/// A template's place that cannot be rendered.
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("{{{{{place}}}}}: {why}")]
pub struct PageError {
    /// What stood between the braces.
    pub place: String,
    /// Why it cannot be rendered.
    pub why: String,
}

fn number(results: &Value, path: &str) -> Result<f64, String> {
    if let Ok(literal) = path.trim().parse::<f64>() {
        return Ok(literal); // a bound written as the template's own: `< 1`
    }
    let v = path
        .trim()
        .split('/')
        .try_fold(results, |v, k| v.get(k))
        .ok_or_else(|| format!("no {} in the experiments' output", path.trim()))?;
    v.as_f64()
        .ok_or_else(|| format!("{} is {v}, not a number", path.trim()))
}

fn compare(results: &Value, expr: &str) -> Result<bool, String> {
    let (op, (a, b)) = if let Some(ab) = expr.split_once(" < ") {
        ('<', ab)
    } else if let Some(ab) = expr.split_once(" > ") {
        ('>', ab)
    } else {
        return Err("a verdict compares with < or >".into());
    };
    let (a, b) = (number(results, a)?, number(results, b)?);
    Ok(if op == '<' { a < b } else { a > b })
}

fn place(results: &Value, inner: &str) -> Result<String, String> {
    if let Some(expr) = inner.strip_prefix("verdict ") {
        return Ok(if compare(results, expr)? {
            "holds"
        } else {
            "does not hold"
        }
        .into());
    }
    let (expr, digits) = inner
        .rsplit_once('|')
        .ok_or("a number needs its decimals: {{PATH|N}}")?;
    let digits: usize = digits
        .trim()
        .parse()
        .map_err(|_| format!("decimals {digits:?} are not a count"))?;
    let v = match expr.split_once(" ÷ ") {
        Some((a, b)) => number(results, a)? / number(results, b)?,
        None => number(results, expr)?,
    };
    Ok(format!("{v:.digits$}"))
}

/// The page: `template` with every place rendered from `results` (`{"fig8": …, "fig9": …}`).
pub fn render(template: &str, results: &Value) -> Result<String, PageError> {
    let mut out = String::with_capacity(template.len());
    let mut rest = template;
    while let Some(i) = rest.find("{{") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        let j = after.find("}}").ok_or_else(|| PageError {
            place: after.chars().take(40).collect(),
            why: "not closed".into(),
        })?;
        let inner = &after[..j];
        out.push_str(&place(results, inner).map_err(|why| PageError {
            place: inner.into(),
            why,
        })?);
        rest = &after[j + 2..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn places_render_numbers_ratios_and_verdicts_and_name_what_is_wrong() {
        let r = json!({"fig9": {"gpc": {"motor_load": 0.0482}, "psd": {"motor_load": 0.1523}}});
        let page = render(
            "GPC {{fig9/gpc/motor_load|3}} N² m² s, {{fig9/gpc/motor_load ÷ fig9/psd/motor_load|2}}×: {{verdict fig9/gpc/motor_load < fig9/psd/motor_load}}; {{verdict fig9/gpc/motor_load > fig9/psd/motor_load}}.",
            &r,
        )
        .unwrap();
        assert_eq!(page, "GPC 0.048 N² m² s, 0.32×: holds; does not hold.");
        let e = render("{{fig9/gpc/motor_lod|3}}", &r).unwrap_err();
        assert_eq!(
            e.to_string(),
            "{{fig9/gpc/motor_lod|3}}: no fig9/gpc/motor_lod in the experiments' output"
        );
        assert!(render("{{fig9/gpc/motor_load}}", &r).is_err());
        assert!(render("{{fig9/gpc|1}}", &r).is_err());
        assert!(render("{{fig9/gpc/motor_load|3", &r).is_err());
    }
}
