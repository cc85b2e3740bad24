#!/usr/bin/env bash
# make-dds-security.sh [--force] DIR [ROLE...]: the DDS Security (OMG DDS
# Security 1.1 builtin plugins) credentials of the cosafe services, for Fast
# DDS (builtin.PKI-DH / Access-Permissions / AES-GCM-GMAC) and Cyclone DDS
# (libdds_security_auth / _ac / _crypto). docs/DDS_SECURITY.md explains them.
#
#   DIR/identity_ca.pem, .key       identity CA (EC prime256v1, 10 years):
#                                   signs the participants' certificates
#   DIR/permissions_ca.pem, .key    permissions CA (EC prime256v1): signs the
#                                   governance and permissions documents
#   DIR/governance.xml, .p7s        domains 0-230: RTPS, discovery and
#                                   liveliness encrypted, unauthenticated
#                                   participants refused, join access
#                                   control on; every topic (cosafe_* and
#                                   any other) read/write access controlled,
#                                   metadata and data encrypted
#   DIR/ROLE/cert.pem, key.pem      the role's identity (subject CN=ROLE,O=cosafe)
#   DIR/ROLE/permissions.xml, .p7s  the role's grant: subscribe to every
#                                   cosafe_* topic, publish its own topics
#                                   (table below), everything else DENY
#
# Default roles: learner env-sim policy-server safety-filter metrics-store
# limb-gateway. Who publishes what (DESIGN.md data flow):
#   env-sim        cosafe_observation, cosafe_transition
#   policy-server  cosafe_nominal_action
#   safety-filter  cosafe_action, cosafe_limb_command (the only one)
#   learner        cosafe_policy_update (the only one)
#   limb-gateway   cosafe_limb_state
#   metrics-store  nothing; any other ROLE: nothing
#
# The .p7s files are S/MIME signed (clear text, detached signature) by the
# permissions CA; the .xml files next to them are only for reading.
# <subject_name> is the certificate subject exactly as OpenSSL prints it in
# RFC 2253 form (CN=ROLE,O=cosafe): Fast DDS 2.9 compares it with the
# certificate's RFC 2253 name, Cyclone DDS 0.10 attribute by attribute.
#
# Idempotent: a DIR this script already completed for the same roles is left
# untouched (exit 0). It refuses (exit 1) a DIR that holds anything else
# unless --force, which replaces the files named above (and nothing else).
# No network access; needs only openssl. Keys are mode 0600.
set -euo pipefail

readonly default_roles=(learner env-sim policy-server safety-filter metrics-store limb-gateway)
readonly days=3650
readonly marker=.cosafe-dds-security

usage() {
  echo "usage: $0 [--force] DIR [ROLE...]   (default roles: ${default_roles[*]})" >&2
  exit 2
}

force=0
args=()
for a in "$@"; do
  case "$a" in
    --force) force=1 ;;
    -h|--help) usage ;;
    -*) echo "$0: unknown option $a" >&2; usage ;;
    *) args+=("$a") ;;
  esac
done
[ "${#args[@]}" -ge 1 ] || usage
dir=${args[0]}
roles=("${args[@]:1}")
[ "${#roles[@]}" -gt 0 ] || roles=("${default_roles[@]}")
for r in "${roles[@]}"; do
  if ! [[ "$r" =~ ^[a-z][a-z0-9-]{0,62}$ ]]; then
    echo "$0: role '$r' must match [a-z][a-z0-9-]* (at most 63 characters)" >&2
    exit 2
  fi
done
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 1; }

# Topics ROLE may publish (space separated).
publishes() {
  case "$1" in
    env-sim) echo "cosafe_observation cosafe_transition" ;;
    policy-server) echo "cosafe_nominal_action" ;;
    safety-filter) echo "cosafe_action cosafe_limb_command" ;;
    learner) echo "cosafe_policy_update" ;;
    limb-gateway) echo "cosafe_limb_state" ;;
    *) echo "" ;;
  esac
}

role_files() { echo "$1/cert.pem $1/key.pem $1/permissions.xml $1/permissions.p7s"; }
top_files="identity_ca.pem identity_ca.key permissions_ca.pem permissions_ca.key governance.xml governance.p7s"

complete() {
  [ -f "$dir/$marker" ] || return 1
  [ "$(cat "$dir/$marker")" = "${roles[*]}" ] || return 1
  for f in $top_files; do [ -s "$dir/$f" ] || return 1; done
  for r in "${roles[@]}"; do
    for f in $(role_files "$r"); do [ -s "$dir/$f" ] || return 1; done
  done
  return 0
}

if [ -e "$dir" ] && [ ! -d "$dir" ]; then
  echo "$0: $dir exists and is not a directory" >&2
  exit 1
fi
if [ -d "$dir" ]; then
  if complete; then
    echo "$dir: complete for roles ${roles[*]}; nothing to do (--force to recreate)"
    exit 0
  fi
  if [ -n "$(ls -A "$dir")" ]; then
    if [ "$force" -ne 1 ]; then
      echo "$0: $dir exists and is not a complete set for roles '${roles[*]}'; refusing to" \
        "overwrite it (use --force, or another DIR)" >&2
      exit 1
    fi
    # Only what this script writes (a previous run's roles come from its marker).
    old_roles=""
    [ -f "$dir/$marker" ] && old_roles=$(cat "$dir/$marker")
    for f in $top_files $marker; do rm -f "$dir/$f"; done
    for r in $old_roles "${roles[@]}"; do
      for f in $(role_files "$r"); do rm -f "$dir/$f"; done
      rmdir "$dir/$r" 2>/dev/null || true
    done
  fi
fi

mkdir -p "$dir"
umask 077
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# The validity of every grant: from yesterday (clock skew) for `days` days.
not_before=$(date -u -d '-1 day' +%Y-%m-%dT%H:%M:%S)
not_after=$(date -u -d "+$((days - 1)) days" +%Y-%m-%dT%H:%M:%S)

make_ca() {
  local name=$1 cn=$2
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -sha256 \
    -keyout "$dir/$name.key" -out "$dir/$name.pem" -days "$days" \
    -subj "/O=cosafe/CN=$cn" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign,digitalSignature" 2>"$tmp/err" ||
    { cat "$tmp/err" >&2; exit 1; }
}

sign() {  # sign IN OUT: S/MIME clear-signed by the permissions CA
  openssl smime -sign -text -in "$1" -out "$2" \
    -signer "$dir/permissions_ca.pem" -inkey "$dir/permissions_ca.key" 2>"$tmp/err" ||
    { cat "$tmp/err" >&2; exit 1; }
}

make_ca identity_ca cosafe-dds-identity-ca
make_ca permissions_ca cosafe-dds-permissions-ca

# The topic rule every topic gets (cosafe_* first, then any other name).
topic_rule() {
  cat <<EOF
      <topic_rule>
        <topic_expression>$1</topic_expression>
        <enable_discovery_protection>true</enable_discovery_protection>
        <enable_liveliness_protection>true</enable_liveliness_protection>
        <enable_read_access_control>true</enable_read_access_control>
        <enable_write_access_control>true</enable_write_access_control>
        <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
        <data_protection_kind>ENCRYPT</data_protection_kind>
      </topic_rule>
EOF
}

{
  cat <<'EOF'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>230</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
EOF
  topic_rule 'cosafe_*'
  topic_rule '*'
  cat <<'EOF'
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
} >"$dir/governance.xml"
sign "$dir/governance.xml" "$dir/governance.p7s"

for r in "${roles[@]}"; do
  mkdir -p "$dir/$r"
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyAgreement"
  } >"$tmp/ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/$r/key.pem" -out "$tmp/csr" -subj "/O=cosafe/CN=$r" 2>"$tmp/err" ||
    { cat "$tmp/err" >&2; exit 1; }
  openssl x509 -req -in "$tmp/csr" -CA "$dir/identity_ca.pem" -CAkey "$dir/identity_ca.key" \
    -CAcreateserial -CAserial "$tmp/serial" -out "$dir/$r/cert.pem" -days "$days" -sha256 \
    -extfile "$tmp/ext" 2>"$tmp/err" || { cat "$tmp/err" >&2; exit 1; }
  subject=$(openssl x509 -in "$dir/$r/cert.pem" -noout -subject -nameopt RFC2253)
  subject=${subject#subject=}
  {
    cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="cosafe_$r">
      <subject_name>$subject</subject_name>
      <validity>
        <not_before>$not_before</not_before>
        <not_after>$not_after</not_after>
      </validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>230</max></id_range></domains>
EOF
    topics=$(publishes "$r")
    if [ -n "$topics" ]; then
      echo "        <publish>"
      echo "          <topics>"
      for t in $topics; do echo "            <topic>$t</topic>"; done
      echo "          </topics>"
      echo "        </publish>"
    fi
    cat <<EOF
        <subscribe>
          <topics>
            <topic>cosafe_*</topic>
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  } >"$dir/$r/permissions.xml"
  sign "$dir/$r/permissions.xml" "$dir/$r/permissions.p7s"
  chmod 644 "$dir/$r/cert.pem" "$dir/$r/permissions.xml" "$dir/$r/permissions.p7s"
  chmod 755 "$dir/$r"
done

chmod 644 "$dir/identity_ca.pem" "$dir/permissions_ca.pem" "$dir/governance.xml" "$dir/governance.p7s"
echo "${roles[*]}" >"$dir/$marker"
chmod 644 "$dir/$marker"
echo "$dir: identity_ca.pem permissions_ca.pem governance.p7s; roles: ${roles[*]}"
