//! URDF text into its description: the links with their `<inertial>`, the
//! joints with their type, origin, axis and `<dynamics>`, and the joints
//! that `<ros2_control>` gives an effort command. No I/O: the caller reads
//! the file and passes its name for the errors.
//!
//! What is read, the rest (visuals, collisions, meshes, limits, gazebo,
//! transmissions, mimic) is ignored, as the URDF spec's defaults say:
//! origin xyz and rpy default to zero, axis to (1, 0, 0), damping and
//! friction to zero; a link without `<inertial>` is massless.

use roxmltree::{Document, Node};

use super::error::UrdfError;
use super::spatial::{Mat3, V3};

/// The joint types this project models.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointType {
    Revolute,
    /// A revolute joint without limits (the same dynamics).
    Continuous,
    Prismatic,
    Fixed,
}

/// A link's `<inertial>`: mass, centre of mass and the tensor about it in
/// axes rotated by `rpy` from the link's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Inertial {
    pub mass: f64,
    pub xyz: V3<f64>,
    pub rpy: V3<f64>,
    pub tensor: Mat3<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub name: String,
    pub inertial: Option<Inertial>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointType,
    pub parent: String,
    pub child: String,
    /// The joint frame in the parent link's frame.
    pub xyz: V3<f64>,
    pub rpy: V3<f64>,
    /// In the joint frame, as written (not normalised).
    pub axis: V3<f64>,
    /// `<dynamics damping>`: a linear damper, N s/m or N m s/rad.
    pub damping: f64,
    /// `<dynamics friction>`: read, not modelled.
    pub friction: f64,
}

/// A URDF file's content, in document order.
#[derive(Clone, Debug, PartialEq)]
pub struct Description {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    /// The joints with `<command_interface name="effort">` under
    /// `<ros2_control>`, in document order; `None` without `<ros2_control>`.
    pub effort_joints: Option<Vec<String>>,
}

/// Parses URDF text; `file` names it in the errors.
pub fn parse(file: &str, text: &str) -> Result<Description, UrdfError> {
    let doc = Document::parse(text).map_err(|e| UrdfError::Xml {
        file: file.into(),
        message: e.to_string(),
    })?;
    let robot = doc.root_element();
    if !robot.has_tag_name("robot") {
        return Err(UrdfError::NotRobot {
            file: file.into(),
            found: robot.tag_name().name().into(),
        });
    }
    let p = Parser { file };
    let name = robot.attribute("name").unwrap_or_default().to_string();
    let mut links = Vec::new();
    let mut joints = Vec::new();
    let mut effort_joints: Option<Vec<String>> = None;
    for node in robot.children().filter(Node::is_element) {
        match node.tag_name().name() {
            "link" => links.push(p.link(node)?),
            "joint" => joints.push(p.joint(node)?),
            "ros2_control" => {
                let list = effort_joints.get_or_insert_with(Vec::new);
                for joint in children(node, "joint") {
                    let effort = children(joint, "command_interface")
                        .any(|c| c.attribute("name") == Some("effort"));
                    if effort {
                        list.push(p.name(joint, "joint", "ros2_control joint")?.to_string());
                    }
                }
            }
            _ => {}
        }
    }
    Ok(Description {
        name,
        links,
        joints,
        effort_joints,
    })
}

fn children<'a, 'i>(node: Node<'a, 'i>, tag: &'static str) -> impl Iterator<Item = Node<'a, 'i>> {
    node.children().filter(move |c| c.has_tag_name(tag))
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &'static str) -> Option<Node<'a, 'i>> {
    children(node, tag).next()
}

struct Parser<'f> {
    file: &'f str,
}

impl Parser<'_> {
    fn missing(&self, element: &str, field: &str) -> UrdfError {
        UrdfError::Missing {
            file: self.file.into(),
            element: element.into(),
            field: field.into(),
        }
    }

    fn name<'a>(&self, node: Node<'a, '_>, kind: &str, what: &str) -> Result<&'a str, UrdfError> {
        node.attribute("name")
            .filter(|n| !n.is_empty())
            .ok_or_else(|| self.missing(&format!("a <{kind}>"), &format!("{what} name")))
    }

    fn number(&self, element: &str, field: &str, value: &str) -> Result<f64, UrdfError> {
        value
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| UrdfError::Number {
                file: self.file.into(),
                element: element.into(),
                field: field.into(),
                value: value.into(),
                expected: "a finite number",
            })
    }

    /// A required numeric attribute.
    fn attribute(
        &self,
        node: Node,
        element: &str,
        field: &str,
        attr: &str,
    ) -> Result<f64, UrdfError> {
        let value = node
            .attribute(attr)
            .ok_or_else(|| self.missing(element, &format!("{field} {attr}")))?;
        self.number(element, &format!("{field} {attr}"), value)
    }

    /// An optional numeric attribute with its default.
    fn optional(
        &self,
        node: Node,
        element: &str,
        field: &str,
        attr: &str,
    ) -> Result<f64, UrdfError> {
        match node.attribute(attr) {
            Some(v) => self.number(element, &format!("{field} {attr}"), v),
            None => Ok(0.0),
        }
    }

    /// "x y z", or `default` when the attribute is absent.
    fn triple(
        &self,
        node: Option<Node>,
        element: &str,
        field: &str,
        attr: &str,
        default: V3<f64>,
    ) -> Result<V3<f64>, UrdfError> {
        let Some(value) = node.and_then(|n| n.attribute(attr)) else {
            return Ok(default);
        };
        let field = format!("{field} {attr}");
        let parts: Vec<&str> = value.split_whitespace().collect();
        if parts.len() != 3 {
            return Err(UrdfError::Number {
                file: self.file.into(),
                element: element.into(),
                field,
                value: value.into(),
                expected: "three numbers",
            });
        }
        let mut out = [0.0; 3];
        for (o, part) in out.iter_mut().zip(parts) {
            *o = self.number(element, &field, part)?;
        }
        Ok(out)
    }

    fn link(&self, node: Node) -> Result<Link, UrdfError> {
        let name = self.name(node, "link", "link")?;
        let element = format!("link `{name}`");
        let inertial = match child(node, "inertial") {
            None => None,
            Some(inertial) => {
                let origin = child(inertial, "origin");
                let xyz = self.triple(origin, &element, "inertial origin", "xyz", [0.0; 3])?;
                let rpy = self.triple(origin, &element, "inertial origin", "rpy", [0.0; 3])?;
                let mass = child(inertial, "mass")
                    .ok_or_else(|| self.missing(&element, "inertial mass"))?;
                let mass = self.attribute(mass, &element, "inertial mass", "value")?;
                let inertia = child(inertial, "inertia")
                    .ok_or_else(|| self.missing(&element, "inertial inertia"))?;
                let mut i = [0.0; 6];
                for (v, attr) in i.iter_mut().zip(["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]) {
                    *v = self.attribute(inertia, &element, "inertia", attr)?;
                }
                let [ixx, ixy, ixz, iyy, iyz, izz] = i;
                Some(Inertial {
                    mass,
                    xyz,
                    rpy,
                    tensor: Mat3([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]),
                })
            }
        };
        Ok(Link {
            name: name.into(),
            inertial,
        })
    }

    fn joint(&self, node: Node) -> Result<Joint, UrdfError> {
        let name = self.name(node, "joint", "joint")?;
        let element = format!("joint `{name}`");
        let kind_text = node
            .attribute("type")
            .ok_or_else(|| self.missing(&element, "type"))?;
        let kind = match kind_text {
            "revolute" => JointType::Revolute,
            "continuous" => JointType::Continuous,
            "prismatic" => JointType::Prismatic,
            "fixed" => JointType::Fixed,
            "floating" | "planar" => {
                return Err(UrdfError::FloatingBase {
                    file: self.file.into(),
                    joint: name.into(),
                    kind: kind_text.into(),
                })
            }
            _ => {
                return Err(UrdfError::UnknownType {
                    file: self.file.into(),
                    joint: name.into(),
                    kind: kind_text.into(),
                })
            }
        };
        let link_of = |tag: &'static str| -> Result<String, UrdfError> {
            child(node, tag)
                .and_then(|n| n.attribute("link"))
                .map(str::to_string)
                .ok_or_else(|| self.missing(&element, &format!("{tag} link")))
        };
        let parent = link_of("parent")?;
        let child_link = link_of("child")?;
        let origin = child(node, "origin");
        let xyz = self.triple(origin, &element, "origin", "xyz", [0.0; 3])?;
        let rpy = self.triple(origin, &element, "origin", "rpy", [0.0; 3])?;
        let axis = self.triple(
            child(node, "axis"),
            &element,
            "axis",
            "xyz",
            [1.0, 0.0, 0.0],
        )?;
        let (damping, friction) = match child(node, "dynamics") {
            Some(d) => (
                self.optional(d, &element, "dynamics", "damping")?,
                self.optional(d, &element, "dynamics", "friction")?,
            ),
            None => (0.0, 0.0),
        };
        Ok(Joint {
            name: name.into(),
            kind,
            parent,
            child: child_link,
            xyz,
            rpy,
            axis,
            damping,
            friction,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(body: &str) -> String {
        format!("<?xml version=\"1.0\"?>\n<robot name=\"r\">{body}</robot>")
    }

    #[test]
    fn reads_joints_inertials_dynamics_and_effort_interfaces() {
        let text = robot(
            r#"<link name="a"/>
               <link name="b"><inertial><origin xyz="0 0 0.5" rpy="0.1 0 0"/><mass value="2"/>
                 <inertia ixx="1" ixy="0.1" ixz="0.2" iyy="3" iyz="0.3" izz="4"/></inertial>
                 <visual><origin xyz="9 9 9"/></visual></link>
               <joint name="j" type="continuous"><parent link="a"/><child link="b"/>
                 <origin xyz="1 2 3"/><axis xyz="0 1 0"/><dynamics damping="0.5" friction="0.1"/></joint>
               <transmission name="t"><joint name="j"/></transmission>
               <ros2_control name="c"><joint name="j"><command_interface name="effort"/></joint>
                 <joint name="k"><command_interface name="position"/></joint></ros2_control>"#,
        );
        let d = parse("r.urdf", &text).expect("parses");
        assert_eq!(d.links.len(), 2);
        assert_eq!(
            d.joints.len(),
            1,
            "the transmission's <joint> is not a joint"
        );
        let j = &d.joints[0];
        assert_eq!(j.kind, JointType::Continuous);
        assert_eq!(
            (j.xyz, j.rpy, j.axis),
            ([1.0, 2.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0])
        );
        assert_eq!((j.damping, j.friction), (0.5, 0.1));
        let i = d.links[1].inertial.as_ref().expect("inertial");
        assert_eq!(
            (i.mass, i.xyz, i.rpy),
            (2.0, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
        );
        assert_eq!(i.tensor.0[1], [0.1, 3.0, 0.3]);
        assert_eq!(d.effort_joints, Some(vec!["j".to_string()]));
    }

    #[test]
    fn a_malformed_number_names_file_joint_and_field() {
        let text = robot(
            r#"<link name="a"/><link name="b"/>
               <joint name="elbow" type="revolute"><parent link="a"/><child link="b"/>
                 <origin xyz="0 0.1x 0"/></joint>"#,
        );
        let e = parse("arm.urdf", &text).unwrap_err();
        assert!(
            matches!(&e, UrdfError::Number { file, element, field, value, .. }
                if file == "arm.urdf" && element == "joint `elbow`" && field == "origin xyz" && value == "0.1x"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "arm.urdf: joint `elbow`: origin xyz = \"0.1x\" is not a finite number"
        );
        let text = robot(
            r#"<link name="b"><inertial><mass value="1"/>
               <inertia ixx="1" ixy="0" ixz="0" iyy="nan" iyz="0" izz="1"/></inertial></link>"#,
        );
        let e = parse("arm.urdf", &text).unwrap_err().to_string();
        assert_eq!(
            e,
            "arm.urdf: link `b`: inertia iyy = \"nan\" is not a finite number"
        );
        let text = robot(r#"<link name="b"><inertial><origin xyz="1 2"/></inertial></link>"#);
        let e = parse("arm.urdf", &text).unwrap_err().to_string();
        assert!(
            e.contains("inertial origin xyz = \"1 2\" is not three numbers"),
            "{e}"
        );
    }

    #[test]
    fn a_floating_or_planar_joint_is_refused() {
        for kind in ["floating", "planar"] {
            let text = robot(&format!(
                r#"<link name="world"/><link name="b"/>
                   <joint name="base" type="{kind}"><parent link="world"/><child link="b"/></joint>"#
            ));
            let e = parse("f.urdf", &text).unwrap_err();
            assert_eq!(
                e,
                UrdfError::FloatingBase {
                    file: "f.urdf".into(),
                    joint: "base".into(),
                    kind: kind.into()
                }
            );
        }
    }

    #[test]
    fn missing_fields_and_bad_documents_are_named() {
        let e = parse("x.urdf", "<robot><link").unwrap_err();
        assert!(matches!(e, UrdfError::Xml { .. }), "{e:?}");
        let e = parse("x.urdf", "<sdf/>").unwrap_err().to_string();
        assert_eq!(
            e,
            "x.urdf: the document's root element is <sdf>, not <robot>"
        );
        let e = parse(
            "x.urdf",
            &robot(r#"<link name="b"><inertial><inertia/></inertial></link>"#),
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "x.urdf: link `b`: inertial mass is missing");
        let e = parse(
            "x.urdf",
            &robot(r#"<joint name="j" type="fixed"><child link="b"/></joint>"#),
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "x.urdf: joint `j`: parent link is missing");
        let e = parse("x.urdf", &robot(r#"<joint name="j" type="ball"/>"#))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.urdf: joint `j`: type \"ball\" is not a URDF joint type"),
            "{e}"
        );
    }
}
