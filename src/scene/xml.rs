//! Expansion of the one MJCF template (`mjcf/workcell.xml`) into a standalone scene string.

use super::{names, Error, SceneSpec, FINGER_TRAVEL};
use std::fmt::Write as _;

/// The workcell template, compiled into the crate.
const WORKCELL_TEMPLATE: &str = include_str!("../../mjcf/workcell.xml");
/// The arm and hand, included textually at the template's `<include>`.
const PANDA_XML: &str = super::ARM_XML;

const INCLUDE_PANDA: &str = r#"<include file="panda.xml"/>"#;
const BLOCKS_MARKER: &str = "<!-- @BLOCKS@ -->";
const KEYFRAME_MARKER: &str = "<!-- @KEYFRAME@ -->";

/// The MJCF of the workcell described by `spec`, as one standalone XML string
/// that MuJoCo (4.1 or 2.2.2) loads from memory (no files, no includes).
///
/// The spec is validated first ([`SceneSpec::validate`]). Block `i` becomes
/// body `block{i}` with free joint `block{i}_free` and box geom
/// `block{i}_geom`; the `home` keyframe holds the arm's rest pose, the
/// fingers at the home opening and every block at its initial pose, and sets
/// the servo controls to that pose.
///
/// ```
/// let xml = rmi::scene::workcell_xml(&rmi::scene::SceneSpec::with_blocks(2))?;
/// assert!(xml.contains(r#"name="block1_geom""#));
/// # Ok::<(), rmi::Error>(())
/// ```
pub fn workcell_xml(spec: &SceneSpec) -> Result<String, Error> {
    spec.validate()?;
    let panda = mujoco_children(PANDA_XML, "mjcf/panda.xml")?;
    let mut xml = WORKCELL_TEMPLATE.to_string();
    for (marker, content) in [
        (INCLUDE_PANDA, panda.to_string()),
        (BLOCKS_MARKER, blocks_xml(spec)),
        (KEYFRAME_MARKER, keyframe_xml(spec)),
    ] {
        xml = replace_once(&xml, marker, &content)?;
    }
    Ok(xml)
}

/// Replaces the single occurrence of `marker` in the template.
fn replace_once(xml: &str, marker: &str, content: &str) -> Result<String, Error> {
    match xml.matches(marker).count() {
        1 => Ok(xml.replacen(marker, content, 1)),
        n => Err(Error::Template {
            file: "mjcf/workcell.xml",
            problem: format!("needs exactly one `{marker}`, found {n}"),
        }),
    }
}

/// The children of the `<mujoco>` root element of an MJCF file: what
/// MuJoCo's `<include>` inserts in place of the include element. Comments and
/// an XML declaration may precede the root.
fn mujoco_children<'a>(xml: &'a str, file: &'static str) -> Result<&'a str, Error> {
    let problem = |what: &str| Error::Template {
        file,
        problem: what.to_string(),
    };
    let mut rest = xml.trim_start();
    loop {
        if let Some(after) = rest.strip_prefix("<!--") {
            let end = after
                .find("-->")
                .ok_or_else(|| problem("unterminated comment"))?;
            rest = after[end + 3..].trim_start();
        } else if let Some(after) = rest.strip_prefix("<?") {
            let end = after
                .find("?>")
                .ok_or_else(|| problem("unterminated XML declaration"))?;
            rest = after[end + 2..].trim_start();
        } else {
            break;
        }
    }
    if !rest.starts_with("<mujoco") {
        return Err(problem("the root element is not <mujoco>"));
    }
    let open_end = rest
        .find('>')
        .ok_or_else(|| problem("unterminated <mujoco> tag"))?
        + 1;
    let close = rest
        .rfind("</mujoco>")
        .ok_or_else(|| problem("no </mujoco>"))?;
    if close < open_end {
        return Err(problem("no content inside <mujoco>"));
    }
    Ok(&rest[open_end..close])
}

fn blocks_xml(spec: &SceneSpec) -> String {
    let mut s = String::new();
    for (i, b) in spec.blocks.iter().enumerate() {
        let [x, y, z] = b.pos;
        let [r, g, bl, a] = b.rgba;
        let h = b.half_size;
        // Writing to a String cannot fail.
        let _ = write!(
            s,
            "\n    <!-- block {i}: {label} -->\n    <body name=\"{body}\" pos=\"{x} {y} {z}\">\n      \
             <freejoint name=\"{joint}\"/>\n      \
             <geom name=\"{geom}\" class=\"block\" size=\"{h} {h} {h}\" rgba=\"{r} {g} {bl} {a}\"/>\n    \
             </body>",
            label = xml_comment_safe(&b.name),
            body = names::block_body(i),
            joint = names::block_joint(i),
            geom = names::block_geom(i),
        );
    }
    s
}

fn keyframe_xml(spec: &SceneSpec) -> String {
    let finger = (0.5 * spec.home_gripper).min(FINGER_TRAVEL);
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut qpos: Vec<f64> = spec.home_arm_qpos.to_vec();
    qpos.extend([finger, finger]);
    for b in &spec.blocks {
        qpos.extend(b.pos);
        qpos.extend([1.0, 0.0, 0.0, 0.0]);
    }
    let mut ctrl: Vec<f64> = spec.home_arm_qpos.to_vec();
    ctrl.push(spec.home_gripper);
    format!(
        "<keyframe>\n    <key name=\"{}\" qpos=\"{}\" ctrl=\"{}\"/>\n  </keyframe>",
        names::HOME_KEY,
        join(&qpos),
        join(&ctrl)
    )
}

/// A label made safe for an XML comment (no `--`, no markup).
fn xml_comment_safe(label: &str) -> String {
    label
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '_' | '.'))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_marker_is_replaced_and_names_follow_the_contract() {
        let xml = workcell_xml(&SceneSpec::with_blocks(4)).expect("valid spec");
        for marker in [INCLUDE_PANDA, BLOCKS_MARKER, KEYFRAME_MARKER] {
            assert!(!xml.contains(marker), "{marker} left in the output");
        }
        for i in 0..4 {
            for name in [
                names::block_body(i),
                names::block_joint(i),
                names::block_geom(i),
            ] {
                assert_eq!(
                    xml.matches(&format!("name=\"{name}\"")).count(),
                    1,
                    "{name}"
                );
            }
        }
        assert!(!xml.contains("name=\"block4\""));
        for name in names::ARM_JOINTS
            .iter()
            .chain(&names::ARM_ACTUATORS)
            .chain(&names::FINGER_JOINTS)
        {
            assert_eq!(
                xml.matches(&format!("name=\"{name}\"")).count(),
                1,
                "{name}"
            );
        }
        assert_eq!(xml.matches("<mujoco model=").count(), 1, "one root element");
    }

    #[test]
    fn keyframe_lists_arm_fingers_and_seven_numbers_per_block() {
        let spec = SceneSpec::with_blocks(3);
        let key = keyframe_xml(&spec);
        let qpos = key
            .split("qpos=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .expect("qpos");
        assert_eq!(qpos.split_whitespace().count(), 9 + 7 * 3);
        let ctrl = key
            .split("ctrl=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .expect("ctrl");
        assert_eq!(ctrl.split_whitespace().count(), 8);
    }

    #[test]
    fn invalid_specs_produce_no_xml() {
        let e = workcell_xml(&SceneSpec::with_blocks(0)).unwrap_err();
        assert!(e.to_string().contains("1 to 6 blocks"), "{e}");
    }

    #[test]
    fn included_file_loses_its_root_and_leading_comments() {
        let inner = mujoco_children("<?xml version=\"1.0\"?>\n<!-- a <mujoco> note -->\n<mujoco model=\"m\">\n<worldbody/>\n</mujoco>\n", "t")
            .expect("well-formed");
        assert_eq!(inner.trim(), "<worldbody/>");
        assert!(mujoco_children("<!-- open", "t").is_err());
        assert!(mujoco_children("<worldbody/>", "t").is_err());
    }

    #[test]
    fn servo_gains_match_the_arm_file() {
        let gains: Vec<f64> = PANDA_XML
            .split("gainprm=\"")
            .skip(1)
            .filter_map(|s| s.split('"').next()?.parse().ok())
            .collect();
        let mut want = crate::scene::ARM_SERVO_KP.to_vec();
        want.push(crate::scene::GRIPPER_SERVO_KP);
        assert_eq!(gains, want);
    }

    #[test]
    fn labels_cannot_break_the_xml() {
        assert_eq!(xml_comment_safe("red --> <x>"), "red  x");
    }
}
