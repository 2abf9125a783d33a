"""How well a part of a turn determines the ellipse (docs/soft-iron.md): the algebraic fit
of plugins/deviation/src/soft_iron.rs, reimplemented in numpy, on 36 readings over an arc of
180..360 deg of a 12 % gain mismatch (radius 20 000 nT, 2 nT noise), 300 trials each.

    python3 scripts/soft_iron_arc.py
"""
import numpy as np
rng = np.random.default_rng(1)
R=20000; k=1.12; sig=2.0
def fit(p):
    m=p.mean(0); q=p-m; s=np.sqrt((q**2).sum(1).mean()); x,y=q[:,0]/s,q[:,1]/s
    A=np.c_[x*x,x*y,y*y,x,y]; c=np.linalg.lstsq(A,np.ones(len(x)),rcond=None)[0]
    M=np.array([[c[0],c[1]/2],[c[1]/2,c[2]]]); b=c[3:]
    cen=-0.5*np.linalg.solve(M,b); g=1-(cen@M@cen+b@cen)
    N=M/(g*s*s); l,V=np.linalg.eigh(N); a=1/np.sqrt(l)
    return max(a)/min(a)
for arc in [180,225,270,315,360]:
    rs=[]
    for t in range(300):
        psi=np.radians(np.linspace(0,arc,36))
        p=np.c_[k*R*np.cos(psi)+300, R*np.sin(psi)-200]+sig*rng.standard_normal((36,2))
        rs.append(fit(p))
    rs=np.array(rs); print(arc, "ratio mean %.6f sd %.2e"%(rs.mean(), rs.std()), "heading err sd deg %.4f"%(np.degrees(rs.std()/2)))
