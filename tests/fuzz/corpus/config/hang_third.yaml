%YAML:1.0
---Y:AML:1.0

en---
eng